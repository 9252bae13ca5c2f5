// y = act(x · Wᵀ + b) (+ r), the kernel for CPU Vulkan drivers (lavapipe, SwiftShader), which run a subgroup
// as one SIMD register. There a buffer or workgroup-memory load inside a loop becomes a per-lane scalar loop
// with a branch per lane (~100 cycles for 8 lanes), while a subgroup broadcast is a register shuffle; so the
// tiled kernel (matmul.wgsl), which reads workgroup memory twice per 16 multiply-adds, spends its time in
// loads. This kernel minimises load instructions. A workgroup of ${THREADS} threads computes ${ROWS} rows x ${4*THREADS} columns;
// thread t owns columns col0 + t + ${THREADS}c (c < 4) of every row. Per 8 steps of k, lane l loads x(row, k + l % 8)
// of each of the ${ROWS} rows once, and step kk takes x(row, k + kk) from lane kk with subgroupBroadcast, so the
// only other loads are the 4 W values per step, each multiplied into ${ROWS} sums.
// Needs subgroups of at least 8 lanes; the host uses the tiled kernel otherwise. Same parameters and
// epilogue as matmul.wgsl (shared/matmul_params.wgsl); CPU reference: src/kernels/cpu/matmul.rs.
// Sums are f32 in k order per output (fma is not guaranteed fused).
// Template shaders/templates/matmul_broadcast.wgsl, expanded by build.rs with ROWS ${ROWS}, THREADS ${THREADS}
// (src/kernels/variants.rs): the broadcast lane must be a constant expression, hence the eight unrolled steps.
// W16 ${W16} picks the weight element type (0: f32, 1: f16 widened to f32 on load, shared/weight_f16.wgsl).

#include "shared/activation.wgsl"
#include "shared/matmul_params.wgsl"

@group(0) @binding(0) var<storage, read> x: array<f32>;
#if W16
#include "shared/weight_f16.wgsl"
#else
#include "shared/weight_f32.wgsl"
#end

const ROWS: u32 = ${ROWS}u;
const COLS: u32 = ${4*THREADS}u;

fn xload(r: u32, kx: u32) -> f32 {
    if r < params.m && kx < params.k {
        return x[params.x_off + r * params.ldx + kx];
    }
    return 0.0;
}

@compute @workgroup_size(${THREADS})
fn main(
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let row0 = wid.y * ROWS;
    let col0 = wid.x * COLS + t;
    // Columns past n read the last row of W (in bounds); their sums are never stored.
    let wb = min(vec4<u32>(col0 + 0u, col0 + ${THREADS}u, col0 + ${2*THREADS}u, col0 + ${3*THREADS}u), vec4<u32>(params.n - 1u)) * params.k;
#unroll r in 0..ROWS
    var acc${r} = vec4<f32>(0.0);
#end
    let kfull = params.k & ~7u;
    var k = 0u;
    for (; k < kfull; k += 8u) {
        let kx = k + (lane & 7u);
#unroll r in 0..ROWS
        let xa${r} = xload(row0 + ${r}u, kx);
#end
#unroll kk in 0..8
        {
            let b = vec4<f32>(wload(wb.x + k + ${kk}u), wload(wb.y + k + ${kk}u), wload(wb.z + k + ${kk}u), wload(wb.w + k + ${kk}u));
#unroll r in 0..ROWS
            acc${r} = acc${r} + subgroupBroadcast(xa${r}, ${kk}u) * b;
#end
        }
#end
    }
    if k < params.k {
        let kx = k + (lane & 7u);
#unroll r in 0..ROWS
        let xa${r} = xload(row0 + ${r}u, kx);
#end
#unroll kk in 0..8
        if k + ${kk}u < params.k {
            let b = vec4<f32>(wload(wb.x + k + ${kk}u), wload(wb.y + k + ${kk}u), wload(wb.z + k + ${kk}u), wload(wb.w + k + ${kk}u));
#unroll r in 0..ROWS
            acc${r} = acc${r} + subgroupBroadcast(xa${r}, ${kk}u) * b;
#end
        }
#end
    }
#unroll r in 0..ROWS
    store_row(row0 + ${r}u, col0, acc${r});
#end
}

fn store_row(r: u32, c: u32, acc: vec4<f32>) {
    if r >= params.m {
        return;
    }
    store(r, c + 0u, acc.x);
    store(r, c + ${THREADS}u, acc.y);
    store(r, c + ${2*THREADS}u, acc.z);
    store(r, c + ${3*THREADS}u, acc.w);
}

