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
    _p0: u32,
}

@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

// A large finite value instead of -inf: exp(NEG - m) is exactly 0 and no inf/NaN arithmetic is involved.
const NEG: f32 = -1.0e30;
