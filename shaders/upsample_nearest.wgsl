// Nearest x2 upsampling [planes, H, W] -> [planes, 2H, 2W] (planes = N * C), as torch
// F.interpolate(scale_factor=2, mode="nearest"): output (oy, ox) copies input (oy / 2, ox / 2). One output
// value per invocation over a 1-D or 2-D grid (i = gid.x + gid.y * nwg.x * 256).

struct Params {
    // planes * 2H * 2W.
    n_out: u32,
    h: u32,
    w: u32,
    _p0: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i >= params.n_out {
        return;
    }
    let w2 = 2u * params.w;
    let plane_out = 2u * params.h * w2;
    let plane = i / plane_out;
    let r = i % plane_out;
    let oy = r / w2;
    let ox = r % w2;
    out[i] = x[(plane * params.h + oy / 2u) * params.w + ox / 2u];
}
