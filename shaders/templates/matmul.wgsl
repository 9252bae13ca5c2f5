// y = act(x · Wᵀ + b) (+ r) with W in PyTorch Linear layout [n, k]. CPU reference: src/kernels/cpu/matmul.rs.
//
// Each workgroup computes a 64x64 tile of y; each of its 16x16 threads a 4x4 block whose rows and columns are
// 16 apart, so a warp's reads of the W tile are consecutive and its stores of y coalesce. x and W tiles
// (64 x 16 each) are staged through workgroup memory, stored k-major so the inner loop reads one column of
// each; the row pitch is 66, not 64, so the transposing stores of the staging step do not all hit one bank.
// Rows of x and y have their own strides and element offsets (ldx/x_off, ldy/y_off), so y can be a column
// slice of a wider tensor and x a column slice of a packed one.
// Sums are f32 in k order per thread (fma is not guaranteed fused).
// Template expanded by build.rs (src/kernels/variants.rs): W16 ${W16} picks the weight element type
// (0: f32, 1: f16 widened to f32 on load, shared/weight_f16.wgsl); module `matmul` is the f32 variant.

#include "shared/activation.wgsl"
#include "shared/matmul_params.wgsl"

@group(0) @binding(0) var<storage, read> x: array<f32>;
#if W16
#include "shared/weight_f16.wgsl"
#else
#include "shared/weight_f32.wgsl"
#end

const BM: u32 = 64u;
const BN: u32 = 64u;
const BK: u32 = 16u;
const PITCH: u32 = 66u;

var<workgroup> xs: array<f32, 1056>; // [BK][PITCH]
var<workgroup> ws: array<f32, 1056>; // [BK][PITCH]

@compute @workgroup_size(16, 16)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tx = lid.x;
    let ty = lid.y;
    let t = ty * 16u + tx;
    let row0 = wid.y * BM;
    let col0 = wid.x * BN;
    // Staging: thread t loads 4 consecutive k of tile row t/4, so 4 threads read one row's 16 k contiguously.
    let lr = t / 4u;
    let lk = (t % 4u) * 4u;
    let xrow = row0 + lr;
    let wrow = col0 + lr;

    // The 4x4 block lives in four vec4 registers: dynamically indexed private arrays stay in memory on
    // some compilers (llvmpipe among them), which made the inner loop ~30x slower there.
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var k0 = 0u; k0 < params.k; k0 += BK) {
        for (var e = 0u; e < 4u; e++) {
            let kk = lk + e;
            let gk = k0 + kk;
            var xv = 0.0;
            if xrow < params.m && gk < params.k {
                xv = x[params.x_off + xrow * params.ldx + gk];
            }
            xs[kk * PITCH + lr] = xv;
            var wv = 0.0;
            if wrow < params.n && gk < params.k {
                wv = wload(wrow * params.k + gk);
            }
            ws[kk * PITCH + lr] = wv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            let base = kk * PITCH;
            let a = vec4<f32>(xs[base + ty], xs[base + ty + 16u], xs[base + ty + 32u], xs[base + ty + 48u]);
            let b = vec4<f32>(ws[base + tx], ws[base + tx + 16u], ws[base + tx + 32u], ws[base + tx + 48u]);
            acc0 = acc0 + a.x * b;
            acc1 = acc1 + a.y * b;
            acc2 = acc2 + a.z * b;
            acc3 = acc3 + a.w * b;
        }
        workgroupBarrier();
    }

    let accs = array<vec4<f32>, 4>(acc0, acc1, acc2, acc3);
    for (var i = 0u; i < 4u; i++) {
        let r = row0 + ty + 16u * i;
        if r >= params.m {
            continue;
        }
        for (var j = 0u; j < 4u; j++) {
            store(r, col0 + tx + 16u * j, accs[i][j]);
        }
    }
}
