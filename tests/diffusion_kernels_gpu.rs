//! The diffusion UNet's simpler kernels (group_norm, upsample_nearest, timestep_embedding, geglu, and the
//! QuickGELU epilogue) against their CPU references over odd sizes, on the GPU with validation on, plus the
//! golden tensors of `mv_tiny` where one isolates a kernel (GroupNorm: `unet_up3` -> `unet_conv_norm_out`
//! and `unet_tr_input` -> `unet_tr_groupnorm`; `unet_t_sinusoid`; GEGLU inside the feed-forward
//! `unet_tr_norm3` -> `unet_tr_ff`).
//!
//! Every comparison checks for NaN/inf, bounds the normalised squared error
//! `sum (got - want)^2 / sum want^2` and the largest absolute difference (printed with the shape on failure),
//! and checks guard words written after each output.

mod support;

use stdgen::kernels::matmul::{record_matmul, record_matmul_kernel, MatmulLayout, Residual};
use stdgen::kernels::timestep_embedding::TimestepEmbedding;
use stdgen::kernels::{self, cpu, Act, KernelFamily};
use support::gpu::{with_gpu, Rng};
use support::ops::*;
use support::Golden;

fn mv_case() -> Golden {
    Golden::open("mv_tiny/case.safetensors")
}

fn mv_unet() -> Golden {
    Golden::open("mv_tiny/unet/diffusion_pytorch_model.safetensors")
}

// GroupNorm: f32 two-pass workgroup reduction vs the f64 reference; outputs O(1) after normalisation
// (gamma <= 1.5, |beta| <= 0.5), so the f32 rounding of mean/rstd gives a few 1e-7 per value. A group of a
// few nearly equal values is ill-conditioned in f32 (torch's too): rounding x and the mean (|x| * 2^-24 each)
// is amplified by rstd, so the bound grows with max |x| * rstd * max gamma over the groups. Measured on
// lavapipe: nse 2.2e-13, max abs 1.4e-6 on the table; 1.4e-5 where that amplification is ~200.
fn group_norm_bound(
    x: &[f32],
    gamma: &[f32],
    n: usize,
    c: usize,
    hw: usize,
    g: usize,
    eps: f32,
) -> Bound {
    let count = c / g * hw;
    let gmax = gamma.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
    let mut amp = 0.0f64;
    for vals in x[..n * c * hw].chunks(count) {
        let mean = vals.iter().map(|&v| v as f64).sum::<f64>() / count as f64;
        let var = vals.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / count as f64;
        let xmax = vals.iter().fold(0.0f64, |m, &v| m.max(v.abs() as f64));
        amp = amp.max(xmax / (var + eps as f64).sqrt() * gmax);
    }
    Bound {
        nse: 1e-12,
        max_abs: (5e-6 + 4.0 * f32::EPSILON as f64 * amp) as f32,
    }
}

#[test]
fn group_norm_matches_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(71);
        let mut errs = Vec::new();
        let mut of_bound = 0.0f32;
        // (channels, groups): one group, the UNet's 4 groups, odd channels per group (3, 7), one channel
        // per group, and Stable Diffusion's 32 groups of 10.
        let cgs: &[(usize, usize)] =
            &[(1, 1), (7, 1), (16, 4), (12, 4), (21, 3), (5, 5), (320, 32)];
        for &n in &[1usize, 3] {
            for &hw in &[1usize, 13, 255, 257, 4099] {
                for &(c, g) in cgs {
                    let len = n * c * hw;
                    // An offset mean checks that the variance is taken around the mean.
                    let x: Vec<f32> = random(&mut rng, len, -2.0, 2.0)
                        .iter()
                        .map(|v| v + 3.0)
                        .collect();
                    let gamma = random(&mut rng, c, 0.5, 1.5);
                    let beta = random(&mut rng, c, -0.5, 0.5);
                    let xt = input(gpu, &b, "gn x", &[n, c, hw], &x);
                    let gt = input(gpu, &b, "gn gamma", &[c], &gamma);
                    let bt = input(gpu, &b, "gn beta", &[c], &beta);
                    for silu in [false, true] {
                        let what = format!("group_norm n {n} c {c} groups {g} hw {hw} silu {silu}");
                        let out = output(gpu, &b, "gn out", &[n, c, hw]);
                        let mut rec = gpu.record("group_norm test");
                        kernels::group_norm::group_norm(
                            &mut rec, &xt, &gt, &bt, g, 1e-5, silu, &out,
                        )
                        .unwrap();
                        rec.submit().unwrap();
                        let want =
                            cpu::group_norm::group_norm(&x, &gamma, &beta, n, c, hw, g, 1e-5, silu);
                        let bound = group_norm_bound(&x, &gamma, n, c, hw, g, 1e-5);
                        let e = compare(&what, &read(&out, &what), &want, bound);
                        of_bound = of_bound.max(e.1 / bound.max_abs);
                        errs.push(e);
                    }
                }
            }
        }
        // More (n, group) pairs than one grid dimension holds (65535 on lavapipe): a 2-D grid of workgroups.
        let (n, c, g, hw) = (2100usize, 32usize, 32usize, 3usize);
        let x = random(&mut rng, n * c * hw, -2.0, 2.0);
        let gamma = random(&mut rng, c, 0.5, 1.5);
        let beta = random(&mut rng, c, -0.5, 0.5);
        let xt = input(gpu, &b, "gn x", &[n, c, hw], &x);
        let gt = input(gpu, &b, "gn gamma", &[c], &gamma);
        let bt = input(gpu, &b, "gn beta", &[c], &beta);
        let out = output(gpu, &b, "gn out", &[n, c, hw]);
        let mut rec = gpu.record("group_norm test");
        kernels::group_norm::group_norm(&mut rec, &xt, &gt, &bt, g, 1e-6, true, &out).unwrap();
        rec.submit().unwrap();
        let want = cpu::group_norm::group_norm(&x, &gamma, &beta, n, c, hw, g, 1e-6, true);
        let what = format!("group_norm n {n} c {c} groups {g} hw {hw} silu true (2-D grid)");
        let bound = group_norm_bound(&x, &gamma, n, c, hw, g, 1e-6);
        let e = compare(&what, &read(&out, &what), &want, bound);
        of_bound = of_bound.max(e.1 / bound.max_abs);
        errs.push(e);
        report("group_norm", &errs);
        println!("group_norm: worst max abs / its bound {of_bound:.3}");
    });
}

// GroupNorm against torch's float32 GroupNorm: both f32, so the golden differs from the exact result by
// torch's own rounding (~1e-7 relative) as well as ours. Measured on lavapipe: nse 8.1e-15, max abs 7.2e-7.
const GROUP_NORM_GOLDEN_BOUND: Bound = Bound {
    nse: 1e-12,
    max_abs: 3e-6,
};

#[test]
fn group_norm_matches_golden_conv_norm_out_and_transformer_norm() {
    with_gpu(|gpu| {
        let b = budget();
        let case = mv_case();
        let unet = mv_unet();
        let mut errs = Vec::new();
        // (input, output, parameter prefix, eps): the UNet's final norm (eps norm_eps 1e-5) and the
        // transformer's input norm (eps 1e-6); 4 groups (norm_num_groups).
        let cases = [
            ("unet_up3", "unet_conv_norm_out", "conv_norm_out", 1e-5f32),
            (
                "unet_tr_input",
                "unet_tr_groupnorm",
                "down_blocks.1.attentions.0.norm",
                1e-6,
            ),
        ];
        for (src, dst, p, eps) in cases {
            let shape = case.shape(src);
            assert_eq!(shape, case.shape(dst), "{src} -> {dst}");
            let x = case.f32(src);
            let gamma = unet.f32(&format!("{p}.weight"));
            let beta = unet.f32(&format!("{p}.bias"));
            let c = shape[1];
            let xt = input(gpu, &b, "gn x", &shape, &x);
            let gt = input(gpu, &b, "gn gamma", &[c], &gamma);
            let bt = input(gpu, &b, "gn beta", &[c], &beta);
            let out = output(gpu, &b, "gn out", &shape);
            let mut rec = gpu.record("group_norm golden");
            kernels::group_norm::group_norm(&mut rec, &xt, &gt, &bt, 4, eps, false, &out).unwrap();
            rec.submit().unwrap();
            let want = case.f32(dst);
            let what = format!("group_norm {src} {shape:?} -> {dst}");
            errs.push(compare(
                &what,
                &read(&out, &what),
                &want,
                GROUP_NORM_GOLDEN_BOUND,
            ));
            // The reference agrees with torch too, so the CPU comparisons above measure against the truth.
            let hw = shape[2] * shape[3];
            let cpu =
                cpu::group_norm::group_norm(&x, &gamma, &beta, shape[0], c, hw, 4, eps, false);
            errs.push(compare(
                &format!("cpu {what}"),
                &cpu,
                &want,
                GROUP_NORM_GOLDEN_BOUND,
            ));
        }
        report("group_norm golden", &errs);
    });
}

#[test]
fn group_norm_refuses_mismatched_shapes() {
    with_gpu(|gpu| {
        let b = budget();
        let x = input(gpu, &b, "x", &[2, 6, 3], &[0.0; 36]);
        let g6 = input(gpu, &b, "g6", &[6], &[0.0; 6]);
        let g5 = input(gpu, &b, "g5", &[5], &[0.0; 5]);
        let out = output(gpu, &b, "out", &[2, 6, 3]);
        let mut rec = gpu.record("group_norm shapes");
        let gn = kernels::group_norm::group_norm;
        // Groups that do not divide the channels are a configuration error (InvalidArgument).
        let err = gn(&mut rec, &x, &g6, &g6, 4, 1e-5, false, &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::InvalidArgument(_)), "{err:?}");
        assert!(err.message().contains("4 groups"), "{}", err.message());
        // Operand shapes are the graph's to get right: a mismatch is a bug of stdgen (Internal).
        let err = gn(&mut rec, &x, &g5, &g6, 3, 1e-5, false, &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        assert!(
            err.message().contains("x [2, 6, 3], gamma [5]"),
            "{}",
            err.message()
        );
        let out2 = output(gpu, &b, "out2", &[2, 3, 6]);
        let err = gn(&mut rec, &x, &g6, &g6, 3, 1e-5, false, &out2).unwrap_err();
        assert!(err.message().contains("out [2, 3, 6]"), "{}", err.message());
    });
}

#[test]
fn upsample_nearest_matches_cpu_reference_exactly() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(72);
        // (n, c, h, w): single value, odd sizes, the UNet's up-block sizes, rows of workgroup size +- 1,
        // and one over 65535 * 256 outputs (a 2-D grid).
        let cases: &[[usize; 4]] = &[
            [1, 1, 1, 1],
            [3, 5, 13, 7],
            [24, 32, 4, 2],
            [24, 16, 8, 4],
            [1, 3, 255, 257],
            [2, 1, 1, 4099],
            [1, 4, 1024, 1100],
        ];
        for &[n, c, h, w] in cases {
            let x = random(&mut rng, n * c * h * w, -10.0, 10.0);
            let xt = input(gpu, &b, "up x", &[n, c, h, w], &x);
            let out = output(gpu, &b, "up out", &[n, c, 2 * h, 2 * w]);
            let mut rec = gpu.record("upsample_nearest test");
            kernels::upsample_nearest::upsample_nearest(&mut rec, &xt, &out).unwrap();
            rec.submit().unwrap();
            let what = format!("upsample_nearest [{n}, {c}, {h}, {w}]");
            let got = read(&out, &what);
            let want = cpu::upsample_nearest::upsample_nearest(&x, n * c, h, w);
            assert_eq!(got.len(), want.len(), "{what}: length");
            if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != want[i].to_bits()) {
                panic!("{what}: value {i} is {} want {}", got[i], want[i]);
            }
            // The reference itself is torch's nearest rule: output (oy, ox) copies input (oy/2, ox/2).
            let (h2, w2) = (2 * h, 2 * w);
            for (i, &v) in want.iter().enumerate().step_by(97) {
                let (p, oy, ox) = (i / (h2 * w2), i / w2 % h2, i % w2);
                assert_eq!(
                    v,
                    x[(p * h + oy / 2) * w + ox / 2],
                    "{what}: reference at {i}"
                );
            }
        }
        let xt = input(gpu, &b, "x", &[1, 2, 3, 4], &[0.0; 24]);
        let out = output(gpu, &b, "out", &[1, 2, 6, 7]);
        let mut rec = gpu.record("upsample_nearest shapes");
        let err = kernels::upsample_nearest::upsample_nearest(&mut rec, &xt, &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        assert!(
            err.message()
                .contains("x [1, 2, 3, 4] and out [1, 2, 6, 7]"),
            "{}",
            err.message()
        );
    });
}

// timestep_embedding: the arguments a = scale * t * f reach ~1000 (2500 with scale 2.5), where one f32 ulp
// of a is 6e-5 (2.4e-4) and sin/cos pass an argument error straight through. The kernel forms a in f32
// exactly as the reference does except for exp (its own polynomial, ~1.5e-7 relative, vs the reference's
// correctly rounded f64 exp; torch's own exp is within ~1 ulp), so the bound is a few ulps of the largest
// argument; then the reduction to [-pi, pi] and the driver's sin/cos add ~1e-7. Measured on lavapipe:
// max abs / largest argument 1.7e-7 (2.4e-4 at a ~ 2500); against the golden (t = 667) 6e-8.
fn timestep_embedding_bound(max_arg: f32) -> Bound {
    Bound {
        nse: 1e-9,
        max_abs: 2.5e-7 * max_arg + 2e-6,
    }
}

#[test]
fn timestep_embedding_matches_golden_unet_t_sinusoid() {
    with_gpu(|gpu| {
        let b = budget();
        let case = mv_case();
        let want = case.f32("unet_t_sinusoid");
        let shape = case.shape("unet_t_sinusoid");
        let t = case.i64("unet_timestep");
        assert_eq!(t.len(), 1);
        // The first UNet call embeds one timestep for all 24 rows (`t.expand(batch)`).
        let ts = vec![t[0] as f32; shape[0]];
        // mv_tiny: time_proj = Timesteps(C0 = 16, flip_sin_to_cos True, freq_shift 0).
        let e = TimestepEmbedding::unet(shape[1], true, 0.0);
        let tt = input(gpu, &b, "timesteps", &[shape[0]], &ts);
        let out = output(gpu, &b, "t_sinusoid", &shape);
        let mut rec = gpu.record("timestep_embedding golden");
        kernels::timestep_embedding::timestep_embedding(&mut rec, &tt, &e, &out).unwrap();
        rec.submit().unwrap();
        let what = format!("timestep_embedding t {} {shape:?} vs unet_t_sinusoid", t[0]);
        let bound = timestep_embedding_bound(t[0] as f32);
        let errs = [
            compare(&what, &read(&out, &what), &want, bound),
            compare(
                &format!("cpu {what}"),
                &cpu::timestep_embedding::timestep_embedding(&ts, &e),
                &want,
                bound,
            ),
        ];
        report("timestep_embedding golden (gpu, cpu)", &errs);
    });
}

#[test]
fn timestep_embedding_matches_cpu_reference_on_odd_dims() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(73);
        let mut errs = Vec::new();
        // Largest error per unit of the largest argument, against the bound's 2.5e-7.
        let mut per_arg = 0.0f32;
        for &batch in &[1usize, 5, 300] {
            for &dim in &[1usize, 2, 3, 13, 16, 255, 257, 320, 1280] {
                // Integer timesteps as the schedulers give them, and fractional ones.
                let ts: Vec<f32> = (0..batch)
                    .map(|i| {
                        let t = rng.uniform(0.0, 1000.0);
                        if i % 2 == 0 {
                            t.floor()
                        } else {
                            t
                        }
                    })
                    .collect();
                let tt = input(gpu, &b, "timesteps", &[batch], &ts);
                for (flip, shift, scale) in
                    [(true, 0.0f32, 1.0f32), (false, 1.0, 1.0), (true, 1.0, 2.5)]
                {
                    // dim 2 with shift 1 divides by zero: refused below.
                    if dim / 2 == 1 && shift == 1.0 {
                        continue;
                    }
                    let e = TimestepEmbedding {
                        dim,
                        flip_sin_to_cos: flip,
                        downscale_freq_shift: shift,
                        scale,
                        max_period: 10000.0,
                    };
                    let out = output(gpu, &b, "temb out", &[batch, dim]);
                    let mut rec = gpu.record("timestep_embedding test");
                    kernels::timestep_embedding::timestep_embedding(&mut rec, &tt, &e, &out)
                        .unwrap();
                    rec.submit().unwrap();
                    let what = format!("timestep_embedding batch {batch} {e:?}");
                    let got = read(&out, &what);
                    let want = cpu::timestep_embedding::timestep_embedding(&ts, &e);
                    if dim % 2 == 1 {
                        assert!(
                            (0..batch).all(|r| got[r * dim + dim - 1].to_bits() == 0),
                            "{what}: odd dim's last column is not +0"
                        );
                    }
                    let max_arg = scale * ts.iter().fold(0.0f32, |m, t| m.max(t.abs()));
                    let bound = timestep_embedding_bound(max_arg);
                    let e = compare(&what, &got, &want, bound);
                    per_arg = per_arg.max(e.1 / max_arg.max(1.0));
                    errs.push(e);
                }
            }
        }
        report("timestep_embedding", &errs);
        println!("timestep_embedding: worst max abs / largest argument {per_arg:.3e}");

        let tt = input(gpu, &b, "t", &[3], &[1.0, 2.0, 3.0]);
        let out = output(gpu, &b, "out", &[3, 2]);
        let mut rec = gpu.record("timestep_embedding shapes");
        let temb = kernels::timestep_embedding::timestep_embedding;
        let err = temb(&mut rec, &tt, &TimestepEmbedding::unet(2, true, 1.0), &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::InvalidArgument(_)), "{err:?}");
        let err = temb(&mut rec, &tt, &TimestepEmbedding::unet(4, true, 0.0), &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        assert!(
            err.message()
                .contains("timesteps [3] and out [3, 2] are not [B] and [B, 4]"),
            "{}",
            err.message()
        );
    });
}

// GEGLU: the shared erfc fit (fractional error < 1.2e-7) on gelu(gate) <= 8, times |a| <= 8, plus the f32
// product's rounding. Measured on lavapipe: nse 8.2e-16, max abs 3.8e-6.
const GEGLU_BOUND: Bound = Bound {
    nse: 1e-12,
    max_abs: 2e-5,
};

#[test]
fn geglu_matches_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(74);
        let mut errs = Vec::new();
        for &m in &[1usize, 13, 300] {
            for &d in &[1usize, 13, 255, 256, 257, 1280] {
                let mut x = random(&mut rng, m * 2 * d, -8.0, 8.0);
                // Gates in GELU's tails (the last row's gate half).
                let gate0 = (m - 1) * 2 * d + d;
                for (i, v) in [0.0, -0.0, 30.0, -30.0, 100.0, -100.0, 1e-8]
                    .iter()
                    .enumerate()
                {
                    if i < d {
                        x[gate0 + i] = *v;
                    }
                }
                let xt = input(gpu, &b, "geglu x", &[m, 2 * d], &x);
                let out = output(gpu, &b, "geglu out", &[m, d]);
                let mut rec = gpu.record("geglu test");
                kernels::geglu::geglu(&mut rec, &xt, &out).unwrap();
                rec.submit().unwrap();
                let what = format!("geglu m {m} d {d}");
                let want = cpu::geglu::geglu(&x, m, d);
                errs.push(compare(&what, &read(&out, &what), &want, GEGLU_BOUND));
            }
        }
        report("geglu", &errs);

        let xt = input(gpu, &b, "x", &[3, 8], &[0.0; 24]);
        let out = output(gpu, &b, "out", &[3, 5]);
        let mut rec = gpu.record("geglu shapes");
        let err = kernels::geglu::geglu(&mut rec, &xt, &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        assert!(
            err.message()
                .contains("x [3, 8] is not [M, 2D] for out [3, 5]"),
            "{}",
            err.message()
        );
    });
}

// The feed-forward of down_blocks[1]'s transformer: Linear(16, 128) -> GEGLU -> Linear(64, 16), all f32 on
// both sides (sums of 16 and 64 terms), outputs O(0.1). Measured on lavapipe: nse 2.8e-14, max abs 1.2e-6.
const GEGLU_GOLDEN_BOUND: Bound = Bound {
    nse: 1e-10,
    max_abs: 1e-5,
};

#[test]
fn geglu_feed_forward_matches_golden_unet_tr_ff() {
    with_gpu(|gpu| {
        let b = budget();
        let case = mv_case();
        let unet = mv_unet();
        let p = "down_blocks.1.attentions.0.transformer_blocks.0.ff.net";
        let shape = case.shape("unet_tr_norm3");
        let c = shape[2];
        let w1 = unet.f32(&format!("{p}.0.proj.weight"));
        let b1 = unet.f32(&format!("{p}.0.proj.bias"));
        let w2 = unet.f32(&format!("{p}.2.weight"));
        let b2 = unet.f32(&format!("{p}.2.bias"));
        let inner = w1.len() / c / 2;
        let xt = input(gpu, &b, "ff x", &shape, &case.f32("unet_tr_norm3"));
        let w1t = input(gpu, &b, "ff w1", &[2 * inner, c], &w1);
        let b1t = input(gpu, &b, "ff b1", &[2 * inner], &b1);
        let w2t = input(gpu, &b, "ff w2", &[c, inner], &w2);
        let b2t = input(gpu, &b, "ff b2", &[c], &b2);
        let h = output(gpu, &b, "ff proj", &[shape[0], shape[1], 2 * inner]);
        let g = output(gpu, &b, "ff gated", &[shape[0], shape[1], inner]);
        let out = output(gpu, &b, "ff out", &shape);
        let mut rec = gpu.record("geglu golden");
        record_matmul(&mut rec, &xt, &w1t, Some(&b1t), None, Act::None, &h).unwrap();
        kernels::geglu::geglu(&mut rec, &h, &g).unwrap();
        record_matmul(&mut rec, &g, &w2t, Some(&b2t), None, Act::None, &out).unwrap();
        rec.submit().unwrap();
        read(&h, "ff proj");
        read(&g, "ff gated");
        let what = format!("geglu feed-forward {shape:?} (inner {inner}) vs unet_tr_ff");
        let e = compare(
            &what,
            &read(&out, &what),
            &case.f32("unet_tr_ff"),
            GEGLU_GOLDEN_BOUND,
        );
        report("geglu golden", &[e]);
    });
}

// QuickGELU through unary: f32 exp rounding only (|x| <= 100 in the tails), as SiLU. Measured on lavapipe:
// nse 2.2e-15, max abs 4.8e-7.
const QUICK_GELU_UNARY_BOUND: Bound = Bound {
    nse: 1e-12,
    max_abs: 1e-5,
};

// QuickGELU in the matmul epilogue: the f32 sums dominate (as the matmul tests' own 1e-10 NMSE). Measured
// on lavapipe (both kernel families): nse 3.8e-14, max abs 1.2e-6.
const QUICK_GELU_MATMUL_BOUND: Bound = Bound {
    nse: 1e-10,
    max_abs: 1e-5,
};

#[test]
fn quick_gelu_act_matches_cpu_reference_in_unary_and_matmul() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(75);
        let mut errs = Vec::new();
        for &n in &[1usize, 13, 255, 257, 100_003] {
            let mut x = random(&mut rng, n, -8.0, 8.0);
            for (i, v) in [0.0, -0.0, 30.0, -30.0, 60.0, -60.0, 100.0, -100.0, 1e-8]
                .iter()
                .enumerate()
            {
                if i < n {
                    x[n - 1 - i] = *v;
                }
            }
            let xt = input(gpu, &b, "qg x", &[n], &x);
            let out = output(gpu, &b, "qg out", &[n]);
            let mut rec = gpu.record("quick_gelu unary test");
            kernels::unary::unary(&mut rec, &xt, Act::QuickGelu, &out).unwrap();
            rec.submit().unwrap();
            let what = format!("unary QuickGelu n {n}");
            let want = cpu::unary::unary(&x, Act::QuickGelu);
            errs.push(compare(
                &what,
                &read(&out, &what),
                &want,
                QUICK_GELU_UNARY_BOUND,
            ));
        }
        report("quick_gelu unary", &errs);

        let mut errs = Vec::new();
        let families: Vec<KernelFamily> = [KernelFamily::Tiled, KernelFamily::Broadcast]
            .into_iter()
            .filter(|f| f.available(gpu))
            .collect();
        for &(m, k, n) in &[
            (1usize, 1usize, 1usize),
            (13, 37, 29),
            (65, 64, 257),
            (200, 96, 130),
        ] {
            let x = random(&mut rng, m * k, -1.0, 1.0);
            let s = 2.0 / (k as f32).sqrt();
            let w = random(&mut rng, n * k, -s, s);
            let bias = random(&mut rng, n, -1.0, 1.0);
            let xt = input(gpu, &b, "qg mm x", &[m, k], &x);
            let wt = input(gpu, &b, "qg mm w", &[n, k], &w);
            let bt = input(gpu, &b, "qg mm b", &[n], &bias);
            let want = cpu::matmul::matmul(&x, &w, Some(&bias), m, k, n, Act::QuickGelu);
            for &family in &families {
                let out = output(gpu, &b, "qg mm out", &[m, n]);
                let mut rec = gpu.record("quick_gelu matmul test");
                record_matmul_kernel(
                    &mut rec,
                    family,
                    &xt.buf,
                    &wt.buf,
                    Some(&bt.buf),
                    Residual::None,
                    Act::QuickGelu,
                    &out.buf,
                    &MatmulLayout::dense(m, k, n),
                )
                .unwrap();
                rec.submit().unwrap();
                let what = format!("matmul {family:?} m {m} k {k} n {n} act QuickGelu");
                errs.push(compare(
                    &what,
                    &read(&out, &what),
                    &want,
                    QUICK_GELU_MATMUL_BOUND,
                ));
            }
        }
        report("quick_gelu matmul", &errs);
    });
}

#[test]
fn strided_copy_matches_cpu_reference_exactly() {
    use stdgen::kernels::cpu::strided_copy::CopyLayout;
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(91);
        // The UNet's uses at the tiny sizes (joint pairs [2, 12, hw*3C] -> [12, 2, ..], row-wise groups
        // [4, 6, h, w*C] -> [4, h, 6, w*C] and back, skip concatenation on channels), odd extents, single
        // values, and one over 65535 * 256 values (a 2-D grid).
        let mut cases = vec![
            CopyLayout::swap_middle(1, 2, 12, 32 * 48),
            CopyLayout::swap_middle(1, 12, 2, 32 * 16),
            CopyLayout::swap_middle(4, 6, 8, 4 * 48),
            CopyLayout::swap_middle(4, 8, 6, 4 * 16),
            CopyLayout::swap_middle(3, 5, 7, 1),
            CopyLayout::swap_middle(1, 1, 1, 1),
            CopyLayout::swap_middle(2, 3, 4099, 5),
            CopyLayout::into_columns(37, 5, 13, 7),
            CopyLayout::into_columns(1, 1, 1, 0),
            CopyLayout::swap_middle(1, 3, 2, 2_900_000),
        ];
        // A window at offsets on both sides with gaps (concatenation of NCHW skips on channels).
        cases.push(CopyLayout {
            extent: [3, 5, 1, 7 * 9],
            src_stride: [5 * 63 + 11, 63, 0],
            src_off: 3,
            dst_stride: [(5 + 4) * 63, 63, 0],
            dst_off: 4 * 63,
        });
        for l in cases {
            let what = format!("strided_copy {l:?}");
            let x = random(&mut rng, l.src_span(), -10.0, 10.0);
            let xt = input(gpu, &b, "copy x", &[x.len()], &x);
            let out = output(gpu, &b, "copy out", &[l.dst_span()]);
            let mut rec = gpu.record("strided_copy test");
            kernels::strided_copy::strided_copy(&mut rec, &xt, &out, &l).unwrap();
            rec.submit().unwrap();
            let got = read(&out, &what);
            // Values the copy does not address keep the guard pattern the output was filled with.
            let mut want = vec![f32::from_bits(support::ops::GUARD_WORD); l.dst_span()];
            cpu::strided_copy::strided_copy(&x, &mut want, &l);
            if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != want[i].to_bits()) {
                panic!("{what}: value {i} is {} want {}", got[i], want[i]);
            }
        }
        // The reference itself: swapping the middle axes of [a, b, c, d] moves (i, j, k, l) to (i, k, j, l).
        let (a, bb, c, d) = (2, 3, 5, 2);
        let x: Vec<f32> = (0..a * bb * c * d).map(|i| i as f32).collect();
        let mut y = vec![0.0; x.len()];
        cpu::strided_copy::strided_copy(&x, &mut y, &CopyLayout::swap_middle(a, bb, c, d));
        for (i, j, k, l) in [(1, 2, 4, 1), (0, 1, 3, 0), (1, 0, 0, 1)] {
            assert_eq!(
                y[((i * c + k) * bb + j) * d + l],
                x[((i * bb + j) * c + k) * d + l]
            );
        }
        // Out-of-range windows are refused, naming the layout and the shapes.
        let xt = input(gpu, &b, "x", &[10], &[0.0; 10]);
        let out = output(gpu, &b, "out", &[10]);
        let mut rec = gpu.record("strided_copy range");
        let err = kernels::strided_copy::strided_copy(
            &mut rec,
            &xt,
            &out,
            &CopyLayout::into_columns(2, 5, 6, 2),
        )
        .unwrap_err();
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        assert!(
            err.message().contains("13 of out [10]"),
            "{}",
            err.message()
        );
    });
}
