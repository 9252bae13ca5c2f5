// The sum of one f32 per thread over a workgroup of 256 threads (tree reduction in workgroup memory), for
// the normalisation kernels (layernorm, group_norm). Every thread gets the total.

var<workgroup> red: array<f32, 256>;

fn workgroup_sum(lid: u32, v: f32) -> f32 {
    red[lid] = v;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s >> 1u) {
        if lid < s {
            red[lid] = red[lid] + red[lid + s];
        }
        workgroupBarrier();
    }
    let total = red[0];
    // Everyone must have read the total before the next reduction overwrites it.
    workgroupBarrier();
    return total;
}
