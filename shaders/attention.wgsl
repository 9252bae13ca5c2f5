// Fused multi-head attention, softmax(q kᵀ / sqrt(head_dim)) v, with an online softmax over key tiles: the
// score matrix is never stored (at full size it would be 16 x 3072 x 2406 floats per call).
// CPU reference: src/kernels/cpu/attention.rs.
//
// One workgroup per (64-query tile, head, batch); one thread per query row keeps its scaled q and its output
// accumulator in registers as 16 vec4 (head_dim <= 64; unused lanes are zero, so every loop has a constant
// trip count and the arrays stay in registers instead of being indexed dynamically). Keys and values come
// through workgroup memory 32 at a time; every thread then reads the same key, which is a broadcast on GPUs
// and a uniform (fast) load on lavapipe. Per tile: all 32 scores first, one rescale of the accumulator by
// exp(old max - new max), then the weighted sum of the tile's values.
// Elements: q(b, i, h, d) = q[q_off + (b*lq + i)*q_stride + h*head_dim + d]; k and v likewise with k_off/v_off
// and kv_stride; out(b, i, h, d) = out[o_off + (b*lq + i)*o_stride + h*head_dim + d].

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

@group(0) @binding(0) var<storage, read> q: array<f32>;
@group(0) @binding(1) var<storage, read> k: array<f32>;
@group(0) @binding(2) var<storage, read> v: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

const BQ: u32 = 64u;
const BKV: u32 = 32u;
const D4: u32 = 16u; // vec4s per row at head_dim 64
// A large finite value instead of -inf: exp(NEG - m) is exactly 0 and no inf/NaN arithmetic is involved.
const NEG: f32 = -1.0e30;

var<workgroup> ks: array<vec4<f32>, 512>; // [BKV][D4]
var<workgroup> vs: array<vec4<f32>, 512>; // [BKV][D4]

fn load4(base: u32, d: u32, valid: bool, which: u32) -> vec4<f32> {
    var r = vec4<f32>(0.0);
    if !valid {
        return r;
    }
    for (var c = 0u; c < 4u; c++) {
        if d + c < params.head_dim {
            if which == 0u {
                r[c] = k[base + d + c];
            } else {
                r[c] = v[base + d + c];
            }
        }
    }
    return r;
}

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_index) t: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let head = wid.y;
    let batch = wid.z;
    let i = wid.x * BQ + t;
    let qvalid = i < params.lq;
    let hd = head * params.head_dim;

    var qr: array<vec4<f32>, 16>;
    var acc: array<vec4<f32>, 16>;
    let qbase = params.q_off + (batch * params.lq + i) * params.q_stride + hd;
    for (var c = 0u; c < D4; c++) {
        var qv = vec4<f32>(0.0);
        if qvalid {
            for (var e = 0u; e < 4u; e++) {
                if c * 4u + e < params.head_dim {
                    qv[e] = q[qbase + c * 4u + e];
                }
            }
        }
        qr[c] = qv * params.scale;
        acc[c] = vec4<f32>(0.0);
    }
    var m_run = NEG;
    var l_run = 0.0;

    for (var j0 = 0u; j0 < params.lk; j0 += BKV) {
        // Stage BKV keys and values: 512 vec4 each, 8 per thread, consecutive threads on consecutive dims.
        for (var it = 0u; it < 8u; it++) {
            let idx = t + 64u * it;
            let key = idx / D4;
            let d = (idx % D4) * 4u;
            let j = j0 + key;
            let valid = j < params.lk;
            let row = (batch * params.lk + j) * params.kv_stride + hd;
            ks[idx] = load4(params.k_off + row, d, valid, 0u);
            vs[idx] = load4(params.v_off + row, d, valid, 1u);
        }
        workgroupBarrier();

        var s: array<f32, 32>;
        var tmax = NEG;
        for (var jj = 0u; jj < BKV; jj++) {
            var dot4 = vec4<f32>(0.0);
            for (var c = 0u; c < D4; c++) {
                dot4 = dot4 + qr[c] * ks[jj * D4 + c];
            }
            var sc = dot4.x + dot4.y + dot4.z + dot4.w;
            if j0 + jj >= params.lk {
                sc = NEG;
            }
            s[jj] = sc;
            tmax = max(tmax, sc);
        }
        let m_new = max(m_run, tmax);
        let corr = exp(m_run - m_new);
        l_run = l_run * corr;
        for (var c = 0u; c < D4; c++) {
            acc[c] = acc[c] * corr;
        }
        for (var jj = 0u; jj < BKV; jj++) {
            let p = exp(s[jj] - m_new);
            l_run = l_run + p;
            for (var c = 0u; c < D4; c++) {
                acc[c] = acc[c] + p * vs[jj * D4 + c];
            }
        }
        m_run = m_new;
        workgroupBarrier();
    }

    if qvalid {
        let obase = params.o_off + (batch * params.lq + i) * params.o_stride + hd;
        let inv = 1.0 / l_run;
        for (var c = 0u; c < D4; c++) {
            let o = acc[c] * inv;
            for (var e = 0u; e < 4u; e++) {
                if c * 4u + e < params.head_dim {
                    out[obase + c * 4u + e] = o[e];
                }
            }
        }
    }
}
