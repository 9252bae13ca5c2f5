// Strided copy of a 4-D block: out[dst_off + i0*t0 + i1*t1 + i2*t2 + i3] = x[src_off + i0*s0 + i1*s1 + i2*s2 + i3]
// for i < (e0, e1, e2, e3), the innermost axis contiguous on both sides. It expresses the axis swaps the
// diffusion UNet's attention variants need (joint colour/normal pairs, row-wise multi-view groups and back),
// concatenation along any axis (a window of a larger output) and slicing. One value per invocation over a
// 1-D or 2-D grid (i = gid.x + gid.y * nwg.x * 256); e0 is implied by n = e0*e1*e2*e3.

struct Params {
    n: u32,
    e1: u32,
    e2: u32,
    e3: u32,
    s0: u32,
    s1: u32,
    s2: u32,
    src_off: u32,
    t0: u32,
    t1: u32,
    t2: u32,
    dst_off: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i >= params.n {
        return;
    }
    let i3 = i % params.e3;
    let r3 = i / params.e3;
    let i2 = r3 % params.e2;
    let r2 = r3 / params.e2;
    let i1 = r2 % params.e1;
    let i0 = r2 / params.e1;
    let src = params.src_off + i0 * params.s0 + i1 * params.s1 + i2 * params.s2 + i3;
    let dst = params.dst_off + i0 * params.t0 + i1 * params.t1 + i2 * params.t2 + i3;
    out[dst] = x[src];
}
