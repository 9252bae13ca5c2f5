// reference_character: the analytic layered anime figure of src/field/reference.rs, function by function.
// Writes one FieldSample (48 bytes) per point: holistic sdf, softmax semantics, colour, zero deformation.
// Invocation `index` (2-D dispatch: gid.x + gid.y * nwg.x * 64) handles point `params.base + index` and writes
// the sample of the same index; invocations at or past `params.count` do nothing.

struct Params {
    count: u32,
    base: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> samples: array<Sample>;
var<immediate> params: Params;

#include "shared/reference_character.wgsl"

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let index = gid.x + gid.y * (nwg.x * 64u);
    if (index >= params.count) {
        return;
    }
    let i = params.base + index;
    samples[i] = eval_sample(points[i].xyz);
}
