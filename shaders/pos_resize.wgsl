// ViT position-table resize: PyTorch upsample_bicubic2d (A = -0.75, align_corners=False) of an n0 x n0
// table [n0*n0, d] to n x n, with the source scale PyTorch derives from the scale factor (n + 0.1) / n0
// (computed on the host: `scale`). One output value per invocation; taps clamped to the border.
// Element offsets let the caller skip the cls row of [1 + n0*n0, d] tables on both sides.

struct Params {
    n0: u32,
    n: u32,
    d: u32,
    scale: f32,
    in_off: u32,
    out_off: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> table: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

fn cubic1(v: f32) -> f32 {
    let a = -0.75;
    return ((a + 2.0) * v - (a + 3.0)) * v * v + 1.0;
}

fn cubic2(v: f32) -> f32 {
    let a = -0.75;
    return ((a * v - 5.0 * a) * v + 8.0 * a) * v - 4.0 * a;
}

fn coeffs(t: f32) -> vec4<f32> {
    let x2 = 1.0 - t;
    return vec4<f32>(cubic2(t + 1.0), cubic1(t), cubic1(x2), cubic2(x2 + 1.0));
}

// Tap base index and fractional offset (PyTorch guard_index_and_lambda).
fn tap_base(src: f32) -> vec2<f32> {
    let i = min(floor(src), f32(params.n0 - 1u));
    return vec2<f32>(i, clamp(src - i, 0.0, 1.0));
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 256u;
    let d = params.d;
    let n = params.n;
    if idx >= n * n * d {
        return;
    }
    let c = idx % d;
    let pix = idx / d;
    let oy = pix / n;
    let ox = pix % n;
    let by = tap_base(params.scale * (f32(oy) + 0.5) - 0.5);
    let bx = tap_base(params.scale * (f32(ox) + 0.5) - 0.5);
    let wy = coeffs(by.y);
    let wx = coeffs(bx.y);
    let last = i32(params.n0) - 1;
    let iy = i32(by.x);
    let ix = i32(bx.x);
    var acc = 0.0;
    for (var ky = 0; ky < 4; ky = ky + 1) {
        let yy = u32(clamp(iy - 1 + ky, 0, last));
        var row = 0.0;
        for (var kx = 0; kx < 4; kx = kx + 1) {
            let xx = u32(clamp(ix - 1 + kx, 0, last));
            row = row + table[params.in_off + (yy * params.n0 + xx) * d + c] * wx[kx];
        }
        acc = acc + row * wy[ky];
    }
    out[params.out_off + idx] = acc;
}
