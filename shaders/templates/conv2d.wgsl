// Conv2d as an implicit GEMM: out[co, p] = bias[co] + sum_k W[co, k] * X[k, p] (+ res), with
// co = output channel (GEMM row, W [cout, cin*kh*kw] in PyTorch layout), p = (image, oy, ox) output pixel
// (GEMM column) and k = (ci, ky, kx), X[k, p] = x[image, ci, oy*stride + ky - pad_top, ox*stride + kx - pad_left]
// or 0 outside the image. The im2col matrix X is never stored: each tile of it is gathered straight into
// workgroup memory. CPU reference: src/kernels/cpu/conv2d.rs.
//
// Tiling as in matmul.wgsl: a 64x64 tile of out per workgroup, 16x16 threads each owning a 4x4 block whose
// rows and columns are 16 apart (a warp's stores of out are consecutive pixels), W and X tiles of 16 k staged
// k-major with row pitch 66. The W tile is staged like matmul's; the X tile is staged with consecutive
// threads on consecutive pixels, so its gathers from one input row are contiguous.
// Only pad_top/pad_left are needed: bottom/right padding is implied by the output size (rows past the input
// read 0), which is how diffusers' Downsample2D pad (0, 1, 0, 1) is expressed.
// Layouts: x is NCHW, or NHWC tokens [n, h*w, cin] (flag 4); out (and res) NCHW, or NHWC (flag 8).
// Sums are f32 in k order per thread.
// Template expanded by build.rs (src/kernels/variants.rs): W16 ${W16} picks the weight element type
// (0: f32, 1: f16 widened to f32 on load, shared/weight_f16.wgsl); module `conv2d` is the f32 variant.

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


const BM: u32 = 64u;
const BN: u32 = 64u;
const BK: u32 = 16u;
const PITCH: u32 = 66u;

var<workgroup> ws: array<f32, 1056>; // [BK][PITCH], rows = output channels
var<workgroup> xs: array<f32, 1056>; // [BK][PITCH], columns = pixels

@compute @workgroup_size(16, 16)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tx = lid.x;
    let ty = lid.y;
    let t = ty * 16u + tx;
    let row0 = wid.y * BM;
    let col0 = wid.x * BN;
    let khw = params.kh * params.kw;
    let kdim = params.cin * khw;
    let ohw = params.oh * params.ow;
    let npix = params.n * ohw;
    let in_nhwc = (params.flags & 4u) != 0u;

    // W staging: thread t loads 4 consecutive k of tile row t/4.
    let lr = t / 4u;
    let lk = (t % 4u) * 4u;
    let wrow = row0 + lr;
    // X staging: thread t loads pixel t%64 at k (t/64)*4 .. +4.
    let xp = t % 64u;
    let xk = (t / 64u) * 4u;
    let gp = col0 + xp;
    let pix_ok = gp < npix;
    let img = gp / ohw;
    let pix = gp % ohw;
    let oy = pix / params.ow;
    let ox = pix % params.ow;

    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var k0 = 0u; k0 < kdim; k0 += BK) {
        for (var e = 0u; e < 4u; e++) {
            let kk = lk + e;
            let gk = k0 + kk;
            var wv = 0.0;
            if wrow < params.cout && gk < kdim {
                wv = wload(wrow * kdim + gk);
            }
            ws[kk * PITCH + lr] = wv;

            let xkk = xk + e;
            let xgk = k0 + xkk;
            var xv = 0.0;
            if pix_ok && xgk < kdim {
                let ci = xgk / khw;
                let r = xgk % khw;
                let iy = oy * params.stride + r / params.kw;
                let ix = ox * params.stride + r % params.kw;
                if iy >= params.pad_top && iy - params.pad_top < params.h && ix >= params.pad_left
                    && ix - params.pad_left < params.w {
                    let yy = iy - params.pad_top;
                    let xx = ix - params.pad_left;
                    if in_nhwc {
                        xv = x[((img * params.h + yy) * params.w + xx) * params.cin + ci];
                    } else {
                        xv = x[((img * params.cin + ci) * params.h + yy) * params.w + xx];
                    }
                }
            }
            xs[xkk * PITCH + xp] = xv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            let base = kk * PITCH;
            let a = vec4<f32>(ws[base + ty], ws[base + ty + 16u], ws[base + ty + 32u], ws[base + ty + 48u]);
            let b = vec4<f32>(xs[base + tx], xs[base + tx + 16u], xs[base + tx + 32u], xs[base + tx + 48u]);
            acc0 = acc0 + a.x * b;
            acc1 = acc1 + a.y * b;
            acc2 = acc2 + a.z * b;
            acc3 = acc3 + a.w * b;
        }
        workgroupBarrier();
    }

    let accs = array<vec4<f32>, 4>(acc0, acc1, acc2, acc3);
    for (var i = 0u; i < 4u; i++) {
        let co = row0 + ty + 16u * i;
        if co >= params.cout {
            continue;
        }
        for (var j = 0u; j < 4u; j++) {
            let p = col0 + tx + 16u * j;
            if p >= npix {
                continue;
            }
            var v = accs[i][j];
            if (params.flags & 1u) != 0u {
                v = v + bias[co];
            }
            var o = ((p / ohw) * params.cout + co) * ohw + p % ohw;
            if (params.flags & 8u) != 0u {
                o = p * params.cout + co;
            }
            if (params.flags & 2u) != 0u {
                v = v + res[o];
            }
            out[o] = v;
        }
    }
}
