// GEGLU's activation (diffusers `GEGLU` after its projection): x [M, 2D] -> out [M, D],
// out[m, d] = x[m, d] * gelu(x[m, D + d]) with the exact (erf) GELU of the shared epilogue. One output value
// per invocation over a 1-D or 2-D grid (i = gid.x + gid.y * nwg.x * 256).

struct Params {
    // M * D.
    n: u32,
    // D.
    d: u32,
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
        let m = i / params.d;
        let j = i % params.d;
        let a = x[2u * m * params.d + j];
        let gate = x[2u * m * params.d + params.d + j];
        out[i] = a * gelu(gate);
    }
}
