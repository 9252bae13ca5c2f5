// Conv2d as an implicit GEMM in the broadcast scheme of matmul_broadcast.wgsl, the conv2d kernel for CPU Vulkan
// drivers (lavapipe, SwiftShader; see that file's header for why broadcast wins there): out[p, co] =
// bias[co] + sum_k X[p, k] * W[co, k] (+ res), with GEMM rows p = (image, oy, ox) output pixels (M = n*oh*ow),
// GEMM columns co output channels (N = cout) and k = (ci, ky, kx) (K = cin*kh*kw; W [cout, K] in PyTorch
// layout, exactly matmul's W [n, k]); X[p, k] = x[image, ci, oy*stride + ky - pad_top, ox*stride + kx - pad_left]
// or 0 outside the image (past K too). The im2col matrix X is never stored.
// A workgroup of ${THREADS} threads computes ${ROWS} pixels x ${4*THREADS} output channels; thread t owns channels
// col0 + t + ${THREADS}c (c < 4) of every pixel. Per 8 steps of k, lane l gathers X(p, k + l % 8) of each of the
// ${ROWS} pixels once, and step kk takes it from lane kk with subgroupBroadcast; the only other loads are the
// 4 W values per step, each multiplied into ${ROWS} sums.
// No division inside the k loop: each pixel's input corner (iy0, ix0) and base offset are computed once
// before it (u32 arithmetic that wraps below 0, so one unsigned compare per axis tests the padding), and
// each lane walks its (ci, ky, kx) forward by 8 per step of the loop with carries instead of dividing k.
// Only pad_top/pad_left are needed: bottom/right padding is implied by the output size (rows past the input
// read 0), as in conv2d.wgsl. Layouts: x is NCHW, or NHWC tokens [n, h*w, cin] (flag 4); out (and res) NCHW,
// or NHWC (flag 8). Same parameters, flags and epilogue as conv2d.wgsl; CPU reference: src/kernels/cpu/conv2d.rs.
// Sums are f32 in k order per output (fma is not guaranteed fused).
// Needs subgroups of at least 8 lanes; the host uses the tiled kernel otherwise.
// Template expanded by build.rs with ROWS ${ROWS}, THREADS ${THREADS} (src/kernels/variants.rs): the broadcast
// lane must be a constant expression, hence the unrolled steps and pixels. W16 ${W16} picks the weight element
// type (0: f32, 1: f16 widened to f32 on load, shared/weight_f16.wgsl).

#include "shared/conv2d_params.wgsl"

@group(0) @binding(0) var<storage, read> x: array<f32>;
#if W16
#include "shared/weight_f16.wgsl"
#else
#include "shared/weight_f32.wgsl"
#end
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read> res: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;


const ROWS: u32 = ${ROWS}u;
const COLS: u32 = ${4*THREADS}u;

// A row past the last pixel: its corner is so far outside the image that no (ky, kx) brings it back.
const NO_PIXEL: u32 = 0x80000000u;

// X(pixel with corner (iy0, ix0) and base offset `base`, the lane's k at (ci, ky, kx), offset koff).
fn xload(iy0: u32, ix0: u32, base: u32, ci: u32, ky: u32, kx: u32, koff: u32) -> f32 {
    if ci < params.cin && iy0 + ky < params.h && ix0 + kx < params.w {
        return x[base + koff];
    }
    return 0.0;
}

// Offset of (ci, ky, kx) from a pixel's base offset.
fn k_offset(ci: u32, ky: u32, kx: u32) -> u32 {
    if (params.flags & 4u) != 0u {
        return (ky * params.w + kx) * params.cin + ci;
    }
    return (ci * params.h + ky) * params.w + kx;
}

@compute @workgroup_size(${THREADS})
fn main(
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let row0 = wid.y * ROWS;
    let col0 = wid.x * COLS + t;
    let kdim = params.cin * params.kh * params.kw;
    let ohw = params.oh * params.ow;
    let npix = params.n * ohw;
    let in_nhwc = (params.flags & 4u) != 0u;
    // Channels past cout read the last row of W (in bounds); their sums are never stored.
    let wb = min(vec4<u32>(col0 + 0u, col0 + ${THREADS}u, col0 + ${2*THREADS}u, col0 + ${3*THREADS}u), vec4<u32>(params.cout - 1u)) * kdim;

    // Per pixel: input corner (iy0, ix0) = (oy*stride - pad_top, ox*stride - pad_left), wrapping below 0, and
    // the offset of x(image, 0, iy0, ix0), walked pixel by pixel from row0 (one division per workgroup).
    var img = row0 / ohw;
    var oy = (row0 % ohw) / params.ow;
    var ox = row0 % params.ow;
#unroll r in 0..ROWS
    var iy${r} = NO_PIXEL;
    var ix${r} = NO_PIXEL;
    var base${r} = 0u;
    if row0 + ${r}u < npix {
        iy${r} = oy * params.stride - params.pad_top;
        ix${r} = ox * params.stride - params.pad_left;
        if in_nhwc {
            base${r} = ((img * params.h + iy${r}) * params.w + ix${r}) * params.cin;
        } else {
            base${r} = (img * params.cin * params.h + iy${r}) * params.w + ix${r};
        }
    }
    ox += 1u;
    if ox == params.ow {
        ox = 0u;
        oy += 1u;
        if oy == params.oh {
            oy = 0u;
            img += 1u;
        }
    }
#end

    // This lane's k = k0 + lane % 8 as (ci, ky, kx); each step of 8 adds (dci, dky, dkx) with carries.
    let khw = params.kh * params.kw;
    let kl = lane & 7u;
    var ci = kl / khw;
    var ky = (kl % khw) / params.kw;
    var kx = kl % params.kw;
    let dci = 8u / khw;
    let dky = (8u % khw) / params.kw;
    let dkx = 8u % params.kw;

#unroll r in 0..ROWS
    var acc${r} = vec4<f32>(0.0);
#end
    let kfull = kdim & ~7u;
    var k = 0u;
    for (; k < kfull; k += 8u) {
        let koff = k_offset(ci, ky, kx);
#unroll r in 0..ROWS
        let xa${r} = xload(iy${r}, ix${r}, base${r}, ci, ky, kx, koff);
#end
#unroll kk in 0..8
        {
            let b = vec4<f32>(wload(wb.x + k + ${kk}u), wload(wb.y + k + ${kk}u), wload(wb.z + k + ${kk}u), wload(wb.w + k + ${kk}u));
#unroll r in 0..ROWS
            acc${r} = acc${r} + subgroupBroadcast(xa${r}, ${kk}u) * b;
#end
        }
#end
        kx += dkx;
        var cy = 0u;
        if kx >= params.kw {
            kx -= params.kw;
            cy = 1u;
        }
        ky += dky + cy;
        var cc = 0u;
        if ky >= params.kh {
            ky -= params.kh;
            cc = 1u;
        }
        ci += dci + cc;
    }
    if k < kdim {
        let koff = k_offset(ci, ky, kx);
#unroll r in 0..ROWS
        let xa${r} = xload(iy${r}, ix${r}, base${r}, ci, ky, kx, koff);
#end
#unroll kk in 0..8
        if k + ${kk}u < kdim {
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

fn store_row(p: u32, c: u32, acc: vec4<f32>) {
    let ohw = params.oh * params.ow;
    if p >= params.n * ohw {
        return;
    }
    // NCHW: out[(image*cout + co)*ohw + pixel]; NHWC: out[p*cout + co].
    var o = (p / ohw) * params.cout * ohw + p % ohw;
    var step = ohw;
    if (params.flags & 8u) != 0u {
        o = p * params.cout;
        step = 1u;
    }
    store(o, c + 0u, step, acc.x);
    store(o, c + ${THREADS}u, step, acc.y);
    store(o, c + ${2*THREADS}u, step, acc.z);
    store(o, c + ${3*THREADS}u, step, acc.w);
}

// out(pixel offset o, channel co) = v + bias[co] (+ res); channels past cout are dropped.
fn store(o: u32, co: u32, step: u32, acc: f32) {
    if co >= params.cout {
        return;
    }
    var v = acc;
    if (params.flags & 1u) != 0u {
        v = v + bias[co];
    }
    let i = o + co * step;
    if (params.flags & 2u) != 0u {
        v = v + res[i];
    }
    out[i] = v;
}
