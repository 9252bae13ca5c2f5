// Fused multi-head attention, softmax(q kᵀ / sqrt(head_dim)) v, with an online softmax over key tiles: the
// score matrix is never stored (at full size it would be 16 x 3072 x 2406 floats per call).
// CPU reference: src/kernels/cpu/attention.rs.
//
// One workgroup per (64-query tile, head x dim chunk, batch); one thread per query row. The head dim is cut
// into chunks of 64: a workgroup owns the output columns of one chunk (wid.y = head * chunks + chunk) and
// keeps their accumulator in registers as up to 16 vec4 (lanes past head_dim are zero). Scores need the whole
// head dim, so they are summed over every chunk of q and k (q re-read per chunk when there is more than one);
// with head_dim <= 64 there is one chunk and q stays in registers. Keys and values come through workgroup
// memory 32 at a time; every thread then reads the same key, which is a broadcast on GPUs and a uniform
// (fast) load on lavapipe. Per tile: all 32 scores first, one rescale of the accumulator by
// exp(old max - new max), then the weighted sum of the tile's values.
// With params.causal, scores of keys j > i are set to NEG (probability exactly 0 once a real key has set the
// running max, which key 0 does in the first tile) and keys past the tile's last query are not visited.
// Elements: q(b, i, h, d) = q[q_off + (b*lq + i)*q_stride + h*head_dim + d]; k and v likewise with k_off/v_off
// and kv_stride; out(b, i, h, d) = out[o_off + (b*lq + i)*o_stride + h*head_dim + d].

#include "shared/attention_params.wgsl"

@group(0) @binding(0) var<storage, read> q: array<f32>;
@group(0) @binding(1) var<storage, read> k: array<f32>;
@group(0) @binding(2) var<storage, read> v: array<f32>;

const BQ: u32 = 64u;
const BKV: u32 = 32u;
const D: u32 = 64u; // columns per dim chunk
const D4: u32 = 16u; // vec4s per chunk row

var<workgroup> ks: array<vec4<f32>, 512>; // [BKV][D4]
var<workgroup> vs: array<vec4<f32>, 512>; // [BKV][D4]

// Elements d..d+3 of the row starting at base, zero past `width` (the chunk's columns) or for an invalid row.
fn load4(base: u32, d: u32, width: u32, valid: bool, which: u32) -> vec4<f32> {
    var r = vec4<f32>(0.0);
    if !valid {
        return r;
    }
    for (var c = 0u; c < 4u; c++) {
        if d + c < width {
            if which == 0u {
                r[c] = k[base + d + c];
            } else {
                r[c] = v[base + d + c];
            }
        }
    }
    return r;
}

// Scaled q of one dim chunk (columns d0..d0+width of this query's head).
fn load_q(qbase: u32, width: u32, valid: bool) -> array<vec4<f32>, 16> {
    var qr: array<vec4<f32>, 16>;
    for (var c = 0u; c < D4; c++) {
        var qv = vec4<f32>(0.0);
        if valid {
            for (var e = 0u; e < 4u; e++) {
                if c * 4u + e < width {
                    qv[e] = q[qbase + c * 4u + e];
                }
            }
        }
        qr[c] = qv * params.scale;
    }
    return qr;
}

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_index) t: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let chunks = (params.head_dim + D - 1u) / D;
    let head = wid.y / chunks;
    let chunk = wid.y % chunks;
    let batch = wid.z;
    let i = wid.x * BQ + t;
    let qvalid = i < params.lq;
    let hd = head * params.head_dim;
    // This workgroup's output columns: c0..c0+cw of the head.
    let c0 = chunk * D;
    let cw = min(D, params.head_dim - c0);

    let qbase = params.q_off + (batch * params.lq + i) * params.q_stride + hd;
    var qr = load_q(qbase, min(D, params.head_dim), qvalid);
    var acc: array<vec4<f32>, 16>;
    for (var c = 0u; c < D4; c++) {
        acc[c] = vec4<f32>(0.0);
    }
    // Dynamic trip counts on purpose: fully unrolled constant loops made lavapipe's LLVM spend minutes
    // building the coroutine frames it uses for barriers; on GPUs the arrays stay small either way.
    let nd4 = (cw + 3u) / 4u;
    var m_run = NEG;
    var l_run = 0.0;
    let kend = key_end(wid.x, BQ);

    for (var j0 = 0u; j0 < kend; j0 += BKV) {
        let nk = min(BKV, params.lk - j0);
        var s: array<f32, 32>; // zero-initialised, as every WGSL var
        for (var sc = 0u; sc < chunks; sc++) {
            let d0 = sc * D;
            let w = min(D, params.head_dim - d0);
            // Stage BKV keys (this score chunk) and, with the first chunk, BKV values (the output chunk):
            // 512 vec4 each, 8 per thread, consecutive threads on consecutive dims.
            for (var it = 0u; it < 8u; it++) {
                let idx = t + 64u * it;
                let key = idx / D4;
                let d = (idx % D4) * 4u;
                let j = j0 + key;
                let valid = j < params.lk;
                let row = (batch * params.lk + j) * params.kv_stride + hd;
                ks[idx] = load4(params.k_off + row + d0, d, w, valid, 0u);
                if sc == 0u {
                    vs[idx] = load4(params.v_off + row + c0, d, cw, valid, 1u);
                }
            }
            if chunks > 1u {
                qr = load_q(qbase + d0, w, qvalid);
            }
            workgroupBarrier();
            let wd4 = (w + 3u) / 4u;
            for (var jj = 0u; jj < nk; jj++) {
                var dot4 = vec4<f32>(0.0);
                for (var c = 0u; c < wd4; c++) {
                    dot4 = dot4 + qr[c] * ks[jj * D4 + c];
                }
                s[jj] = s[jj] + (dot4.x + dot4.y + dot4.z + dot4.w);
            }
            if sc + 1u < chunks {
                // The next chunk overwrites ks.
                workgroupBarrier();
            }
        }

        if params.causal != 0u {
            for (var jj = 0u; jj < nk; jj++) {
                if j0 + jj > i {
                    s[jj] = NEG;
                }
            }
        }
        var tmax = NEG;
        for (var jj = 0u; jj < nk; jj++) {
            tmax = max(tmax, s[jj]);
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
        let obase = params.o_off + (batch * params.lq + i) * params.o_stride + hd + c0;
        let inv = 1.0 / l_run;
        for (var c = 0u; c < nd4; c++) {
            let o = acc[c] * inv;
            for (var e = 0u; e < 4u; e++) {
                if c * 4u + e < cw {
                    out[obase + c * 4u + e] = o[e];
                }
            }
        }
    }
}
