// Fused multi-head attention, softmax(q kᵀ / sqrt(head_dim)) v, with an online softmax over key tiles: the
// score matrix is never stored (at full size it would be 16 x 3072 x 2406 floats per call).
// CPU reference: src/kernels/cpu/attention.rs.
//
// One workgroup per (64-query tile, head, batch); one thread per query row keeps its scaled q and its output
// accumulator in registers as up to 16 vec4 (head_dim <= 64; lanes past head_dim are zero). Keys and values come
// through workgroup memory 32 at a time; every thread then reads the same key, which is a broadcast on GPUs
// and a uniform (fast) load on lavapipe. Per tile: all 32 scores first, one rescale of the accumulator by
// exp(old max - new max), then the weighted sum of the tile's values.
// Elements: q(b, i, h, d) = q[q_off + (b*lq + i)*q_stride + h*head_dim + d]; k and v likewise with k_off/v_off
// and kv_stride; out(b, i, h, d) = out[o_off + (b*lq + i)*o_stride + h*head_dim + d].

#include "shared/attention_params.wgsl"

@group(0) @binding(0) var<storage, read> q: array<f32>;
@group(0) @binding(1) var<storage, read> k: array<f32>;
@group(0) @binding(2) var<storage, read> v: array<f32>;

const BQ: u32 = 64u;
const BKV: u32 = 32u;
const D4: u32 = 16u; // vec4s per row at head_dim 64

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
    // Dynamic trip counts on purpose: fully unrolled constant loops made lavapipe's LLVM spend minutes
    // building the coroutine frames it uses for barriers; on GPUs the arrays stay small either way.
    let nd4 = (params.head_dim + 3u) / 4u;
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

        let nk = min(BKV, params.lk - j0);
        var s: array<f32, 32>;
        var tmax = NEG;
        for (var jj = 0u; jj < nk; jj++) {
            var dot4 = vec4<f32>(0.0);
            for (var c = 0u; c < nd4; c++) {
                dot4 = dot4 + qr[c] * ks[jj * D4 + c];
            }
            let sc = dot4.x + dot4.y + dot4.z + dot4.w;
            s[jj] = sc;
            tmax = max(tmax, sc);
        }
        let m_new = max(m_run, tmax);
        let corr = exp(m_run - m_new);
        l_run = l_run * corr;
        for (var c = 0u; c < nd4; c++) {
            acc[c] = acc[c] * corr;
        }
        for (var jj = 0u; jj < nk; jj++) {
            let p = exp(s[jj] - m_new);
            l_run = l_run + p;
            for (var c = 0u; c < nd4; c++) {
                acc[c] = acc[c] + p * vs[jj * D4 + c];
            }
        }
        m_run = m_new;
        workgroupBarrier();
    }

    if qvalid {
        let obase = params.o_off + (batch * params.lq + i) * params.o_stride + hd;
        let inv = 1.0 / l_run;
        for (var c = 0u; c < nd4; c++) {
            let o = acc[c] * inv;
            for (var e = 0u; e < 4u; e++) {
                if c * 4u + e < params.head_dim {
                    out[obase + c * 4u + e] = o[e];
                }
            }
        }
    }
}
