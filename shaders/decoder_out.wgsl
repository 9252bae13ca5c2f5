// The triplane decoder's output transforms, writing what the extraction reads.
// `samples`: heads [count, 11] = (sdf, rgb logits 3, deformation raw 3, semantic logits 4) -> FieldSample
// (12 floats: sdf, semantics 4, rgb 3, deformation 3, pad) at index base + i: softmax semantics,
// rgb = sigmoid(x) * 1.002 - 0.001, deformation = tanh(x) * scale. One sample per invocation.
// `weights`: raw net_weight [count, 21] -> 0.1 * raw at row base + i, zero for cube ids past the grid (as
// the CPU field does). One value per invocation.

struct Params {
    count: u32,
    base: u32,
    n_cubes: u32,
    deformation_scale: f32,
}

@group(0) @binding(0) var<storage, read> heads: array<f32>;
@group(0) @binding(1) var<storage, read_write> samples: array<f32>;
@group(0) @binding(2) var<storage, read> cubes: array<u32>;
@group(0) @binding(3) var<storage, read_write> weights: array<f32>;

var<immediate> params: Params;

const HEADS: u32 = 11u;
const WEIGHTS: u32 = 21u;

// tanh without the overflow of exp(2x) at large |x| (the builtin may be lowered to that formula).
fn tanh_stable(x: f32) -> f32 {
    let e = exp(-2.0 * abs(x));
    let t = (1.0 - e) / (1.0 + e);
    return select(t, -t, x < 0.0);
}

@compute @workgroup_size(64)
fn samples_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if i >= params.count {
        return;
    }
    let h = i * HEADS;
    let o = (params.base + i) * 12u;
    samples[o] = heads[h];
    var m = heads[h + 7u];
    for (var s = 1u; s < 4u; s++) {
        m = max(m, heads[h + 7u + s]);
    }
    var e: array<f32, 4>;
    var sum = 0.0;
    for (var s = 0u; s < 4u; s++) {
        e[s] = exp(heads[h + 7u + s] - m);
        sum += e[s];
    }
    for (var s = 0u; s < 4u; s++) {
        samples[o + 1u + s] = e[s] / sum;
    }
    for (var a = 0u; a < 3u; a++) {
        let sig = 1.0 / (1.0 + exp(-heads[h + 1u + a]));
        samples[o + 5u + a] = sig * 1.002 - 0.001;
        samples[o + 8u + a] = params.deformation_scale * tanh_stable(heads[h + 4u + a]);
    }
    samples[o + 11u] = 0.0;
}

@compute @workgroup_size(256)
fn weights_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 256u;
    if idx >= params.count * WEIGHTS {
        return;
    }
    let row = idx / WEIGHTS;
    let j = idx % WEIGHTS;
    var v = 0.0;
    if cubes[params.base + row] < params.n_cubes {
        v = 0.1 * heads[idx];
    }
    weights[(params.base + row) * WEIGHTS + j] = v;
}
