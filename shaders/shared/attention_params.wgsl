// Parameters and the output binding shared by the two attention kernels (attention.wgsl and
// templates/attention_broadcast.wgsl); each declares q, k and v (bindings 0-2) with its own element type.

struct Params {
    lq: u32,
    lk: u32,
    head_dim: u32,
    q_stride: u32,
    kv_stride: u32,
    o_stride: u32,
    q_off: u32,
    k_off: u32,
    v_off: u32,
    o_off: u32,
    scale: f32,
    // 1: causal mask, key j > query i gets no weight (CLIP's text encoder); 0: every key.
    causal: u32,
}

@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

// A large finite value instead of -inf: exp(NEG - m) is exactly 0 and no inf/NaN arithmetic is involved.
const NEG: f32 = -1.0e30;

// Keys this workgroup's queries (wid_x*bq .. wid_x*bq+bq-1) can see: all, or with the causal mask none past the
// last one. Uniform over the workgroup, so the key loop's barriers and broadcasts stay in uniform control flow.
fn key_end(wid_x: u32, bq: u32) -> u32 {
    if params.causal != 0u {
        return min(params.lk, (wid_x + 1u) * bq);
    }
    return params.lk;
}
