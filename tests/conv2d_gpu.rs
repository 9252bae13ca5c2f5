//! The `conv2d` kernels (implicit GEMM), both families (tiled `conv2d`, broadcast `conv2d_broadcast` and
//! its narrow twin), against their CPU reference over odd sizes, strides 1 and 2, 1x1 and 3x3 kernels,
//! symmetric and asymmetric (Downsample2D) padding, bias / residual epilogues and the NCHW and
//! channels-last layouts, on the GPU with validation on; plus the reference itself against a direct
//! evaluation of PyTorch's Conv2d formula, and shape errors.

mod support;

use stdgen::gpu::Gpu;
use stdgen::kernels::conv2d::{conv2d, conv2d_kernel, Conv2dShape, BROADCAST_WIDE_MIN_COUT};
use stdgen::kernels::cpu;
use stdgen::kernels::KernelFamily;
use support::gpu::{with_gpu, Rng};
use support::ops::*;

/// The families to test on `gpu`: tiled always, broadcast where the device can run it.
fn families(gpu: &Gpu) -> Vec<KernelFamily> {
    let all = [KernelFamily::Tiled, KernelFamily::Broadcast];
    let can: Vec<KernelFamily> = all.into_iter().filter(|f| f.available(gpu)).collect();
    if can.len() < all.len() {
        println!("conv2d: this device cannot run the broadcast family; testing tiled only");
    }
    can
}

/// The kernel `family` must run for `cout` output channels and f16 (or f32) weights.
fn expected_kernel(family: KernelFamily, cout: usize, f16: bool) -> String {
    let wide = cout >= BROADCAST_WIDE_MIN_COUT;
    let name = match (family, f16) {
        (KernelFamily::Tiled, false) => "conv2d",
        (KernelFamily::Tiled, true) => "conv2d_f16",
        (KernelFamily::Broadcast, false) if wide => "conv2d_broadcast",
        (KernelFamily::Broadcast, true) if wide => "conv2d_broadcast_f16",
        (KernelFamily::Broadcast, false) => "conv2d_broadcast_narrow",
        (KernelFamily::Broadcast, true) => "conv2d_broadcast_narrow_f16",
    };
    format!("{name}.main")
}

// f32 sums of K = cin*kh*kw products of values in [-1, 1] in k order against the f64 reference: the
// rounding error grows like sqrt(K) * 2^-24 * |terms|; K <= 588 here, outputs are O(1..10).
// Measured on lavapipe, both families: worst nse 1.8e-13, worst max abs 1.1e-5 (K = 588, |out| up to ~25)
// over the table.
const BOUND: Bound = Bound {
    nse: 1e-12,
    max_abs: 2e-5,
};

fn shape(
    [n, cin, h, w, cout]: [usize; 5],
    k: usize,
    stride: usize,
    pad: [usize; 4],
    layouts: (bool, bool),
) -> Conv2dShape {
    Conv2dShape {
        n,
        cin,
        h,
        w,
        cout,
        kh: k,
        kw: k,
        stride,
        pad,
        in_nhwc: layouts.0,
        out_nhwc: layouts.1,
    }
}

#[test]
fn conv2d_matches_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(91);
        let mut errs = Vec::new();
        let nchw = (false, false);
        // (sizes [n, cin, h, w, cout], k, stride, pad, layouts, bias, residual)
        let cases: Vec<(Conv2dShape, bool, bool)> = vec![
            (shape([2, 5, 13, 7, 3], 3, 1, [1; 4], nchw), true, false),
            (shape([2, 5, 13, 7, 3], 1, 1, [0; 4], nchw), true, true),
            (
                shape([2, 5, 13, 7, 3], 3, 2, [0, 1, 0, 1], nchw),
                true,
                false,
            ),
            (shape([2, 5, 13, 7, 3], 3, 2, [1; 4], nchw), false, false),
            (shape([1, 1, 1, 1, 1], 1, 1, [0; 4], nchw), true, false),
            (shape([1, 1, 1, 1, 1], 3, 1, [1; 4], nchw), true, true),
            // Output channels and pixels across several 64-wide tiles (65 = tile + 1, 63 = tile - 1).
            (shape([2, 19, 9, 11, 65], 3, 1, [1; 4], nchw), true, true),
            (
                shape([1, 16, 16, 8, 63], 3, 2, [0, 1, 0, 1], nchw),
                true,
                false,
            ),
            (
                shape([3, 7, 5, 17, 2], 3, 1, [2, 0, 1, 2], nchw),
                true,
                false,
            ),
            // Tokens in and out (the VAE attention's projections).
            (
                shape([2, 5, 13, 7, 3], 1, 1, [0; 4], (false, true)),
                true,
                false,
            ),
            (
                shape([2, 5, 13, 7, 3], 1, 1, [0; 4], (true, false)),
                true,
                true,
            ),
            (
                shape([2, 5, 13, 7, 3], 3, 1, [1; 4], (true, true)),
                true,
                true,
            ),
            // The broadcast tiles' edges: 128 pixels per workgroup (M = 129, 127, 126, 256, 198, 65), 128
            // (wide, from 96 channels) or 32 (narrow) channels (N = 257, 192, 129, 96, 95, 65, 33, 31, 4),
            // K not a multiple of 8 (9, 18, 45, 54, 171) or below it (1x1: K = 1, 7), cin = 1, cout = 4.
            (shape([1, 5, 5, 13, 257], 3, 1, [1; 4], nchw), true, true),
            (shape([1, 19, 7, 9, 192], 3, 1, [1; 4], nchw), true, false),
            (shape([1, 3, 43, 3, 96], 3, 1, [1; 4], nchw), true, true),
            (
                shape([1, 5, 127, 1, 95], 3, 1, [1; 4], (true, true)),
                true,
                true,
            ),
            (shape([1, 6, 16, 16, 31], 3, 1, [1; 4], nchw), false, true),
            (
                shape([1, 2, 43, 3, 129], 3, 1, [1; 4], (true, false)),
                true,
                false,
            ),
            (shape([1, 1, 13, 5, 4], 3, 1, [1; 4], nchw), true, false),
            (shape([1, 1, 9, 7, 65], 1, 1, [0; 4], nchw), false, true),
            (
                shape([2, 7, 9, 11, 4], 1, 1, [0; 4], (false, true)),
                true,
                false,
            ),
            (
                shape([3, 8, 13, 11, 33], 3, 2, [0, 1, 0, 1], nchw),
                true,
                true,
            ),
            // Kernels wider than the 8 k a broadcast step covers (CLIP's 14x14 / stride 14 patch embedding:
            // K = 588) and smaller than 3 (2x2 / stride 2, K = 12).
            (shape([2, 3, 28, 42, 5], 14, 14, [0; 4], nchw), false, false),
            (
                shape([1, 3, 9, 7, 97], 2, 2, [0, 1, 0, 1], nchw),
                true,
                true,
            ),
        ];
        for family in families(gpu) {
            for &(s, with_bias, with_res) in &cases {
                let (oh, ow) = s.out_size().unwrap();
                let n_out = s.n * s.cout * oh * ow;
                let x = random(&mut rng, s.n * s.cin * s.h * s.w, -1.0, 1.0);
                let w = random(&mut rng, s.cout * s.cin * s.kh * s.kw, -1.0, 1.0);
                let bias = random(&mut rng, s.cout, -1.0, 1.0);
                let res = random(&mut rng, n_out, -1.0, 1.0);
                let xt = input(gpu, &b, "conv x", &[s.n * s.cin * s.h * s.w], &x);
                let wt = input(gpu, &b, "conv w", &[s.cout, s.cin, s.kh, s.kw], &w);
                let bt = input(gpu, &b, "conv bias", &[s.cout], &bias);
                let rt = input(gpu, &b, "conv residual", &[n_out], &res);
                let out = output(gpu, &b, "conv out", &[n_out]);
                let mut rec = gpu.record("conv2d test");
                conv2d_kernel(
                    &mut rec,
                    family,
                    &xt,
                    &wt,
                    with_bias.then_some(&bt),
                    with_res.then_some(&rt),
                    &s,
                    &out,
                )
                .unwrap();
                let t = rec.submit().unwrap();
                let ran: Vec<&str> = t.kernels.iter().map(|k| k.0).collect();
                assert_eq!(ran, [expected_kernel(family, s.cout, false)], "{s:?}");
                let what = format!("conv2d {family:?} {s:?} bias {with_bias} residual {with_res}");
                let got = read(&out, &what);
                let want = cpu::conv2d::conv2d(
                    &x,
                    &w,
                    with_bias.then_some(&bias[..]),
                    with_res.then_some(&res[..]),
                    &s,
                );
                errs.push(compare(&what, &got, &want, BOUND));
            }
        }
        report("conv2d", &errs);
    });
}

/// The reference against PyTorch's Conv2d formula written out directly (padded input, NCHW), so a shared
/// indexing mistake of kernel and reference cannot pass the GPU test.
#[test]
fn conv2d_reference_is_pytorch_conv2d() {
    let mut rng = Rng(92);
    for (s, pad) in [
        (
            shape([2, 3, 6, 5, 4], 3, 2, [0, 1, 0, 1], (false, false)),
            [0, 1, 0, 1],
        ),
        (shape([1, 2, 5, 7, 3], 3, 1, [1; 4], (false, false)), [1; 4]),
    ] {
        let x = random(&mut rng, s.n * s.cin * s.h * s.w, -1.0, 1.0);
        let w = random(&mut rng, s.cout * s.cin * 9, -1.0, 1.0);
        let got = cpu::conv2d::conv2d(&x, &w, None, None, &s);
        let (ph, pw) = (s.h + pad[0] + pad[1], s.w + pad[2] + pad[3]);
        let mut xp = vec![0.0f64; s.n * s.cin * ph * pw];
        for b in 0..s.n {
            for c in 0..s.cin {
                for y in 0..s.h {
                    for xx in 0..s.w {
                        xp[((b * s.cin + c) * ph + y + pad[0]) * pw + xx + pad[2]] =
                            x[((b * s.cin + c) * s.h + y) * s.w + xx] as f64;
                    }
                }
            }
        }
        let (oh, ow) = ((ph - 3) / s.stride + 1, (pw - 3) / s.stride + 1);
        assert_eq!(got.len(), s.n * s.cout * oh * ow);
        for b in 0..s.n {
            for o in 0..s.cout {
                for oy in 0..oh {
                    for ox in 0..ow {
                        let mut acc = 0.0f64;
                        for c in 0..s.cin {
                            for ky in 0..3 {
                                for kx in 0..3 {
                                    acc += w[((o * s.cin + c) * 3 + ky) * 3 + kx] as f64
                                        * xp[((b * s.cin + c) * ph + oy * s.stride + ky) * pw
                                            + ox * s.stride
                                            + kx];
                                }
                            }
                        }
                        let g = got[((b * s.cout + o) * oh + oy) * ow + ox];
                        assert!((g as f64 - acc).abs() < 1e-6, "{s:?} at {b} {o} {oy} {ox}");
                    }
                }
            }
        }
    }
}

#[test]
fn conv2d_refuses_shapes_that_do_not_agree() {
    with_gpu(|gpu| {
        let b = budget();
        let s = Conv2dShape::nchw(1, 2, 4, 4, 3, 3, 1, 1);
        let x = input(gpu, &b, "x", &[1, 2, 4, 4], &[0.0; 32]);
        let w_bad = input(gpu, &b, "w", &[3, 2, 1, 1], &[0.0; 6]);
        let w = input(gpu, &b, "w", &[3, 2, 3, 3], &[0.0; 54]);
        let out = output(gpu, &b, "out", &[1, 3, 4, 4]);
        let out_bad = output(gpu, &b, "out", &[1, 3, 2, 2]);
        let tiny = Conv2dShape::nchw(1, 2, 1, 1, 3, 3, 1, 0);
        let x1 = input(gpu, &b, "x1", &[1, 2, 1, 1], &[0.0; 2]);
        let mut rec = gpu.record("conv2d shapes");
        let err = conv2d(&mut rec, &x, &w_bad, None, None, &s, &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        for family in families(gpu) {
            let err =
                conv2d_kernel(&mut rec, family, &x, &w_bad, None, None, &s, &out).unwrap_err();
            assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
            assert!(
                err.message().contains("weight [3, 2, 1, 1]"),
                "{}",
                err.message()
            );
            let err =
                conv2d_kernel(&mut rec, family, &x, &w, None, None, &s, &out_bad).unwrap_err();
            assert!(
                err.message().contains("out [1, 3, 2, 2]"),
                "{}",
                err.message()
            );
            let err =
                conv2d_kernel(&mut rec, family, &x1, &w, None, None, &tiny, &out).unwrap_err();
            assert!(
                err.message().contains("larger than the padded input"),
                "{}",
                err.message()
            );
        }
    });
}

/// f16 weights (`Tensor::from_slice_f16`, kernel variants `conv2d_f16`, `conv2d_broadcast[_narrow]_f16`): 3x3 stride 1 and 2 and 1x1, odd
/// channel counts (3, 5, 17, 33, 257), so weight rows of odd length start in the high half of a word. The
/// reference is the f32 one on the f16-rounded weights, within the f32 bound (weights widen exactly, sums
/// stay f32); the unrounded weights must be measurably farther away.
#[test]
fn conv2d_f16_weights_match_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(93);
        let mut errs = Vec::new();
        let mut nearest_unrounded = f64::INFINITY;
        let nchw = (false, false);
        let cases: Vec<(Conv2dShape, bool, bool)> = vec![
            (shape([2, 3, 13, 7, 5], 3, 1, [1; 4], nchw), true, false),
            (
                shape([1, 5, 9, 11, 17], 3, 2, [0, 1, 0, 1], nchw),
                true,
                true,
            ),
            (shape([2, 17, 7, 5, 33], 1, 1, [0; 4], nchw), false, true),
            (shape([1, 33, 6, 5, 65], 3, 1, [1; 4], nchw), true, false),
            (
                shape([1, 33, 9, 9, 3], 3, 2, [1; 4], (true, true)),
                true,
                true,
            ),
            (shape([1, 1, 1, 1, 1], 1, 1, [0; 4], nchw), false, false),
            // The wide broadcast tile (>= 96 channels) with f16 weights, K = 45 and rows of odd length.
            (shape([1, 5, 9, 8, 257], 3, 1, [1; 4], nchw), true, true),
        ];
        for family in families(gpu) {
            for &(s, with_bias, with_res) in &cases {
                let (oh, ow) = s.out_size().unwrap();
                let n_out = s.n * s.cout * oh * ow;
                let x = random(&mut rng, s.n * s.cin * s.h * s.w, -1.0, 1.0);
                let w = random(&mut rng, s.cout * s.cin * s.kh * s.kw, -1.0, 1.0);
                let bias = random(&mut rng, s.cout, -1.0, 1.0);
                let res = random(&mut rng, n_out, -1.0, 1.0);
                let xt = input(gpu, &b, "conv x", &[s.n * s.cin * s.h * s.w], &x);
                let wt = stdgen::gpu::Tensor::from_slice_f16(
                    gpu,
                    &b,
                    "conv w f16",
                    &[s.cout, s.cin, s.kh, s.kw],
                    &w,
                )
                .unwrap();
                let bt = input(gpu, &b, "conv bias", &[s.cout], &bias);
                let rt = input(gpu, &b, "conv residual", &[n_out], &res);
                let out = output(gpu, &b, "conv out", &[n_out]);
                let mut rec = gpu.record("conv2d f16 test");
                conv2d_kernel(
                    &mut rec,
                    family,
                    &xt,
                    &wt,
                    with_bias.then_some(&bt),
                    with_res.then_some(&rt),
                    &s,
                    &out,
                )
                .unwrap();
                let t = rec.submit().unwrap();
                // The f16 weight picks the kernel variant.
                let ran: Vec<&str> = t.kernels.iter().map(|k| k.0).collect();
                assert_eq!(ran, [expected_kernel(family, s.cout, true)], "{s:?}");
                let what =
                    format!("conv2d f16 {family:?} {s:?} bias {with_bias} residual {with_res}");
                let got = read(&out, &what);
                let reference = |w: &[f32]| {
                    cpu::conv2d::conv2d(
                        &x,
                        w,
                        with_bias.then_some(&bias[..]),
                        with_res.then_some(&res[..]),
                        &s,
                    )
                };
                let want = reference(&cpu::matmul::f16_rounded(&w));
                errs.push(compare(&what, &got, &want, BOUND));
                if s.cin * s.kh * s.kw > 1 {
                    let far = compare(
                        &what,
                        &got,
                        &reference(&w),
                        Bound {
                            nse: 1.0,
                            max_abs: 1.0,
                        },
                    );
                    nearest_unrounded = nearest_unrounded.min(far.0);
                }
            }
        }
        report("conv2d f16 weights", &errs);
        println!(
            "conv2d f16 weights: nse against unrounded weights at least {nearest_unrounded:.3e}"
        );
        assert!(
            nearest_unrounded > 100.0 * BOUND.nse,
            "the f16 kernel looks like it reads unrounded weights (nse {nearest_unrounded:e})"
        );
    });
}
