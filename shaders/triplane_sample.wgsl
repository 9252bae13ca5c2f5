// Triplane features at 3-D points: grid_sample(bilinear, padding 'zeros', align_corners=False) of planes
// [3, c, r, r] at the plane coordinates of each point (plane 0 = (x, y), 1 = (x, z), 2 = (z, y); first =
// width), out [m, 3c] = concat(plane 0, plane 1, plane 2). One output value per invocation.
// Bounds are tested in float so points far outside the box never reach an f32 -> int conversion.

struct Params {
    m: u32,
    c: u32,
    r: u32,
    _p0: u32,
}

@group(0) @binding(0) var<storage, read> planes: array<f32>;
@group(0) @binding(1) var<storage, read> points: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

fn tap(base: u32, tx: f32, ty: f32, rf: f32) -> f32 {
    if tx >= 0.0 && ty >= 0.0 && tx < rf && ty < rf {
        return planes[base + u32(ty) * params.r + u32(tx)];
    }
    return 0.0;
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 256u;
    let c = params.c;
    if idx >= params.m * 3u * c {
        return;
    }
    let pt = idx / (3u * c);
    let rem = idx % (3u * c);
    let plane = rem / c;
    let ch = rem % c;
    let px = points[pt * 3u];
    let py = points[pt * 3u + 1u];
    let pz = points[pt * 3u + 2u];
    var u = px;
    var v = py;
    if plane == 1u {
        v = pz;
    } else if plane == 2u {
        u = pz;
    }
    let rf = f32(params.r);
    let ix = ((u + 1.0) * rf - 1.0) * 0.5;
    let iy = ((v + 1.0) * rf - 1.0) * 0.5;
    let x0 = floor(ix);
    let y0 = floor(iy);
    let fx = ix - x0;
    let fy = iy - y0;
    let base = (plane * c + ch) * params.r * params.r;
    var acc = tap(base, x0, y0, rf) * ((1.0 - fx) * (1.0 - fy));
    acc = acc + tap(base, x0 + 1.0, y0, rf) * (fx * (1.0 - fy));
    acc = acc + tap(base, x0, y0 + 1.0, rf) * ((1.0 - fx) * fy);
    acc = acc + tap(base, x0 + 1.0, y0 + 1.0, rf) * (fx * fy);
    out[idx] = acc;
}
