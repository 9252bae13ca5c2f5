// Elementwise sum out = a + b (residual connections, position embeddings). One value per invocation over
// a 1-D or 2-D grid (i = gid.x + gid.y * nwg.x * 256). `out` may be the same buffer as `a` or `b`: each
// invocation reads its element before writing it.

struct Params {
    n: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i < params.n {
        out[i] = a[i] + b[i];
    }
}
