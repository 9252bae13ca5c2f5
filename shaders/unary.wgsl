// Elementwise activation out = act(x), act as in `kernels::Act` (0 none, 1 exact GELU, 2 SiLU, 3 ReLU, 4 QuickGELU).
// The activations are the shared epilogue code of the matmul kernels, so both paths round alike.

struct Params {
    n: u32,
    act: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

#include "shared/activation.wgsl"

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i < params.n {
        out[i] = apply_act(params.act, x[i]);
    }
}
