// Push-pull hole filling on a mip pyramid of RGBA8 texels (packed u32, r in the low byte), all levels in
// one buffer; alpha 0 marks an empty texel, anything else a filled one.
// `pull`: level l (src, sw x sh) -> level l + 1 (dst, dw x dh = ceil halves): each dst texel is the rounded
// integer mean of its filled 2 x 2 children (alpha 255), or empty if none is filled.
// `push`: level l (dst, dw x dh, finer) from level l + 1 (src, coarser): an empty texel takes its parent
// (x / 2, y / 2). One texel per invocation; integer arithmetic, so the CPU reference is bit-exact.

struct Params {
    src_offset: u32,
    src_width: u32,
    src_height: u32,
    dst_offset: u32,
    dst_width: u32,
    dst_height: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read_write> levels: array<u32>;

var<immediate> params: Params;

@compute @workgroup_size(64)
fn pull(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if i >= params.dst_width * params.dst_height {
        return;
    }
    let x = i % params.dst_width;
    let y = i / params.dst_width;
    var sum = vec3<u32>(0u);
    var n = 0u;
    for (var b = 0u; b < 2u; b++) {
        for (var a = 0u; a < 2u; a++) {
            let sx = 2u * x + a;
            let sy = 2u * y + b;
            if sx >= params.src_width || sy >= params.src_height {
                continue;
            }
            let c = levels[params.src_offset + sy * params.src_width + sx];
            if (c >> 24u) == 0u {
                continue;
            }
            sum += vec3<u32>(c & 0xffu, (c >> 8u) & 0xffu, (c >> 16u) & 0xffu);
            n += 1u;
        }
    }
    var out = 0u;
    if n > 0u {
        let m = (sum + vec3<u32>(n / 2u)) / n;
        out = m.x | (m.y << 8u) | (m.z << 16u) | (255u << 24u);
    }
    levels[params.dst_offset + i] = out;
}

@compute @workgroup_size(64)
fn push(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if i >= params.dst_width * params.dst_height {
        return;
    }
    let c = levels[params.dst_offset + i];
    if (c >> 24u) != 0u {
        return;
    }
    let x = i % params.dst_width;
    let y = i / params.dst_width;
    levels[params.dst_offset + i] = levels[params.src_offset + (y / 2u) * params.src_width + x / 2u];
}
