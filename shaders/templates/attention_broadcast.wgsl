// Fused multi-head attention for CPU Vulkan drivers (lavapipe), softmax(q kᵀ / sqrt(head_dim)) v with an online
// softmax over keys; the score matrix is never stored. Same parameters, bindings, dispatch and element
// layout as attention.wgsl, whose comment describes them; CPU reference: src/kernels/cpu/attention.rs.
//
// On a CPU driver a subgroup is one SIMD register, every load inside a loop is a per-lane scalar loop, and
// dynamically indexed private arrays live in memory; attention.wgsl reads workgroup memory once per
// multiply-add there. Here each thread owns ${QUERIES} queries (t + ${THREADS} n, n < ${QUERIES}) and keeps their q and accumulators
// in named vec4 registers (head_dim <= 64, zero-padded), and 8 keys at a time come in with one row load per
// lane, shared by the ${QUERIES} x 8 queries of the subgroup: lane l loads key
// j + l % 8 and value j + l % 8 (16 vec4 each), and key kk of the step reaches every lane by
// subgroupBroadcast(.., kk). Needs subgroups of at least 8 lanes, and head_dim, strides and offsets that
// are multiples of 4 (q, k and v are read as vec4); the host uses attention.wgsl otherwise.
// With params.causal, a key j > i scores NEG (weight exactly 0: key 0, in the first step, sets a real running
// max) and keys past the workgroup's last query are not visited.
// Template shaders/templates/attention_broadcast.wgsl, expanded by build.rs with THREADS ${THREADS}, QUERIES ${QUERIES}
// (src/kernels/variants.rs; constant broadcast lanes, hence the unrolled code).

#include "shared/attention_params.wgsl"

@group(0) @binding(0) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> v: array<vec4<f32>>;

const BQ: u32 = ${THREADS*QUERIES}u;

// Vec4 c of a row starting at vec4 index base4; zero past head_dim or for an invalid row.
fn row4_q(base4: u32, c: u32, valid: bool) -> vec4<f32> {
    if valid && 4u * c < params.head_dim {
        return q[base4 + c];
    }
    return vec4<f32>(0.0);
}

fn row4_k(base4: u32, c: u32, valid: bool) -> vec4<f32> {
    if valid && 4u * c < params.head_dim {
        return k[base4 + c];
    }
    return vec4<f32>(0.0);
}

fn row4_v(base4: u32, c: u32, valid: bool) -> vec4<f32> {
    if valid && 4u * c < params.head_dim {
        return v[base4 + c];
    }
    return vec4<f32>(0.0);
}

fn hsum(a: vec4<f32>) -> f32 {
    return a.x + a.y + a.z + a.w;
}

@compute @workgroup_size(${THREADS})
fn main(
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let head = wid.y;
    let batch = wid.z;
    let hd = head * params.head_dim;
#unroll n in 0..QUERIES
    let i${n} = wid.x * BQ + t + ${THREADS*n}u;
    let qvalid${n} = i${n} < params.lq;
    let qbase${n} = (params.q_off + (batch * params.lq + i${n}) * params.q_stride + hd) / 4u;
#unroll c in 0..16
    let q${n}_${c} = row4_q(qbase${n}, ${c}u, qvalid${n}) * params.scale;
#end
#unroll c in 0..16
    var a${n}_${c} = vec4<f32>(0.0);
#end
    var m${n} = NEG;
    var l${n} = 0.0;
#end
    let kend = key_end(wid.x, BQ);
    for (var j0 = 0u; j0 < kend; j0 += 8u) {
        let j = j0 + (lane & 7u);
        let valid = j < params.lk;
        let row = (batch * params.lk + j) * params.kv_stride + hd;
        let kb = (params.k_off + row) / 4u;
        let vb = (params.v_off + row) / 4u;
#unroll c in 0..16
        let k${c} = row4_k(kb, ${c}u, valid);
#end
#unroll c in 0..16
        let v${c} = row4_v(vb, ${c}u, valid);
#end
#unroll n in 0..QUERIES
#unroll kk in 0..8
        var s${n}_${kk} = NEG;
#end
#end
#unroll kk in 0..8
        if j0 + ${kk}u < params.lk {
#unroll c in 0..16
            let kc${c} = subgroupBroadcast(k${c}, ${kk}u);
#end
#unroll n in 0..QUERIES
            var d${n} = vec4<f32>(0.0);
#unroll c in 0..16
            d${n} = d${n} + q${n}_${c} * kc${c};
#end
            s${n}_${kk} = select(hsum(d${n}), NEG, params.causal != 0u && j0 + ${kk}u > i${n});
#end
        }
#end
#unroll n in 0..QUERIES
        let tmax${n} = max(max(max(s${n}_0, s${n}_1), max(s${n}_2, s${n}_3)), max(max(s${n}_4, s${n}_5), max(s${n}_6, s${n}_7)));
        let mn${n} = max(m${n}, tmax${n});
        let corr${n} = exp(m${n} - mn${n});
        l${n} = l${n} * corr${n};
#unroll c in 0..16
        a${n}_${c} = a${n}_${c} * corr${n};
#end
#end
#unroll kk in 0..8
#unroll n in 0..QUERIES
        let p${n}_${kk} = exp(s${n}_${kk} - mn${n});
        l${n} = l${n} + p${n}_${kk};
#end
#unroll c in 0..16
        let vc${kk}_${c} = subgroupBroadcast(v${c}, ${kk}u);
#unroll n in 0..QUERIES
        a${n}_${c} = a${n}_${c} + p${n}_${kk} * vc${kk}_${c};
#end
#end
#end
#unroll n in 0..QUERIES
        m${n} = mn${n};
#end
    }
#unroll n in 0..QUERIES
    if qvalid${n} {
        let obase = params.o_off + (batch * params.lq + i${n}) * params.o_stride + hd;
        let inv = 1.0 / l${n};
#unroll c in 0..16
        store4(obase, ${4*c}u, a${n}_${c} * inv);
#end
    }
#end
}

fn store4(base: u32, d: u32, o: vec4<f32>) {
    if d < params.head_dim { out[base + d] = o.x; }
    if d + 1u < params.head_dim { out[base + d + 1u] = o.y; }
    if d + 2u < params.head_dim { out[base + d + 2u] = o.z; }
    if d + 3u < params.head_dim { out[base + d + 3u] = o.w; }
}
