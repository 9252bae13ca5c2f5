//! The network ops (layernorm, add, unary, patch_embed, conv_transpose, pos_resize, triplane_sample)
//! against their CPU references over odd sizes, on the GPU with validation on, plus the golden tensors of
//! `slrm_tiny` for the ops whose conventions are easy to get subtly wrong (position resize, patch conv,
//! triplane sampling).
//!
//! Every comparison checks for NaN/inf, bounds the normalised squared error
//! `sum (got - want)^2 / sum want^2` and the largest absolute difference, and checks guard words written
//! after each output.

mod support;

use stdgen::kernels::{self, cpu, Act};
use support::gpu::{with_gpu, Rng};
use support::ops::*;
use support::Golden;

// LayerNorm: f32 two-pass reduction vs the f64 reference; values O(1) after normalisation.
const LAYERNORM_BOUND: Bound = Bound {
    nse: 1e-11,
    max_abs: 2e-5,
};

#[test]
fn layernorm_matches_cpu_reference_with_and_without_modulation() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(11);
        let mut errs = Vec::new();
        for &rows in &[1usize, 13, 401, 2406] {
            for &dim in &[1usize, 48, 63, 255, 257, 768, 1024] {
                // An offset mean checks that the variance is taken around the mean.
                let x: Vec<f32> = random(&mut rng, rows * dim, -2.0, 2.0)
                    .iter()
                    .map(|v| v + 3.0)
                    .collect();
                let gamma = random(&mut rng, dim, 0.5, 1.5);
                let beta = random(&mut rng, dim, -0.5, 0.5);
                let xt = input(gpu, &b, "ln x", &[rows, dim], &x);
                let gt = input(gpu, &b, "ln gamma", &[dim], &gamma);
                let bt = input(gpu, &b, "ln beta", &[dim], &beta);
                // Modulation as the ViT uses it: groups of tokens per view, shift_mlp/scale_mlp slices of
                // the [groups, 4*dim] adaLN output.
                let rpg = if rows % 401 == 0 { 401 } else { 5 };
                let groups = rows.div_ceil(rpg);
                let ada = random(&mut rng, groups * 4 * dim, -1.0, 1.0);
                let at = input(gpu, &b, "ln ada", &[groups, 4 * dim], &ada);
                for modulate in [false, true] {
                    let what = format!("layernorm rows {rows} dim {dim} modulate {modulate}");
                    let eps = if modulate { 1e-12 } else { 1e-5 };
                    let out = output(gpu, &b, "ln out", &[rows, dim]);
                    let m = modulate.then_some(kernels::layernorm::Modulation {
                        ada: &at,
                        shift_offset: 2 * dim,
                        scale_offset: 3 * dim,
                        rows_per_group: rpg,
                        stride: 4 * dim,
                    });
                    let mut rec = gpu.record("layernorm test");
                    kernels::layernorm::layernorm(&mut rec, &xt, &gt, &bt, eps, m, &out).unwrap();
                    rec.submit().unwrap();
                    let cm = modulate.then_some(cpu::layernorm::Modulation {
                        shift: &ada[2 * dim..],
                        scale: &ada[3 * dim..],
                        rows_per_group: rpg,
                        stride: 4 * dim,
                    });
                    let want = cpu::layernorm::layernorm(&x, &gamma, &beta, rows, dim, eps, cm);
                    errs.push(compare(&what, &read(&out, &what), &want, LAYERNORM_BOUND));
                }
            }
        }
        report("layernorm", &errs);
    });
}

#[test]
fn layernorm_refuses_mismatched_shapes() {
    with_gpu(|gpu| {
        let b = budget();
        let x = input(gpu, &b, "x", &[2, 4], &[0.0; 8]);
        let g = input(gpu, &b, "g", &[3], &[0.0; 3]);
        let out = output(gpu, &b, "out", &[2, 4]);
        let mut rec = gpu.record("layernorm shapes");
        let err =
            kernels::layernorm::layernorm(&mut rec, &x, &g, &g, 1e-5, None, &out).unwrap_err();
        // Operand shapes are the graph's to get right: a mismatch is a bug of stdgen (Internal).
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        assert!(
            err.message().contains("x [2, 4], gamma [3]"),
            "{}",
            err.message()
        );
        // A modulation tensor too short for the groups is refused too.
        let g4 = input(gpu, &b, "g4", &[4], &[0.0; 4]);
        let ada = input(gpu, &b, "ada", &[1, 16], &[0.0; 16]);
        let m = kernels::layernorm::Modulation {
            ada: &ada,
            shift_offset: 0,
            scale_offset: 4,
            rows_per_group: 1,
            stride: 16,
        };
        let err =
            kernels::layernorm::layernorm(&mut rec, &x, &g4, &g4, 1e-5, Some(m), &out).unwrap_err();
        assert!(matches!(err, stdgen::Error::Internal(_)), "{err:?}");
        assert!(
            err.message()
                .contains("needs 24 values, ada [1, 16] has 16"),
            "{}",
            err.message()
        );
    });
}

#[test]
fn add_matches_cpu_reference_exactly() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(12);
        for &n in &[1usize, 13, 255, 256, 257, 1_000_003] {
            let x = random(&mut rng, n, -10.0, 10.0);
            let y = random(&mut rng, n, -10.0, 10.0);
            let (xt, yt) = (input(gpu, &b, "a", &[n], &x), input(gpu, &b, "b", &[n], &y));
            let out = output(gpu, &b, "add out", &[n]);
            let mut rec = gpu.record("add test");
            kernels::add::add(&mut rec, &xt, &yt, &out).unwrap();
            // In place, as residual connections use it.
            kernels::add::add(&mut rec, &xt, &yt, &xt).unwrap();
            rec.submit().unwrap();
            let want = cpu::add::add(&x, &y);
            let what = format!("add n {n}");
            let got = read(&out, &what);
            assert_eq!(got.len(), want.len(), "{what}: length");
            assert!(
                got.iter()
                    .zip(&want)
                    .all(|(g, w)| g.to_bits() == w.to_bits()),
                "{what}"
            );
            assert_eq!(xt.to_vec().unwrap(), want, "{what} in place");
        }
    });
}

// GELU: the shared erfc fit (fractional error < 1.2e-7) scaled by |x|/2 <= 50;
// SiLU/none/ReLU: f32 exp rounding only.
const UNARY_BOUND: Bound = Bound {
    nse: 1e-12,
    max_abs: 1e-5,
};

#[test]
fn unary_matches_cpu_reference() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(13);
        let mut errs = Vec::new();
        for act in [Act::None, Act::Gelu, Act::Silu, Act::Relu, Act::QuickGelu] {
            for &n in &[1usize, 13, 255, 257, 100_003] {
                let mut x = random(&mut rng, n, -8.0, 8.0);
                // Tails where erf and exp saturate.
                for (i, v) in [0.0, -0.0, 30.0, -30.0, 100.0, -100.0, 1e-8]
                    .iter()
                    .enumerate()
                {
                    if i < n {
                        x[n - 1 - i] = *v;
                    }
                }
                let xt = input(gpu, &b, "unary x", &[n], &x);
                let out = output(gpu, &b, "unary out", &[n]);
                let mut rec = gpu.record("unary test");
                kernels::unary::unary(&mut rec, &xt, act, &out).unwrap();
                rec.submit().unwrap();
                let what = format!("unary {act:?} n {n}");
                let want = cpu::unary::unary(&x, act);
                errs.push(compare(&what, &read(&out, &what), &want, UNARY_BOUND));
            }
        }
        report("unary", &errs);
    });
}

#[test]
fn activation_reference_matches_known_values() {
    // erf-based GELU at points with known values (float64 references).
    let cases = [
        (0.0f32, 0.0f32),
        (1.0, 0.841_344_7),
        (-1.0, -0.158_655_25),
        (3.0, 2.995_950_5),
        (-3.0, -0.004_049_694),
        (5.0, 4.999_998_6),
        (-5.0, -1.433_257e-6),
    ];
    for (x, want) in cases {
        let got = cpu::activation::gelu(x);
        assert!(
            (got - want).abs() <= 1e-6 * want.abs().max(1e-3),
            "gelu({x}) = {got}, want {want}"
        );
    }
    assert!((cpu::activation::silu(2.0) - 1.761_594_2).abs() < 1e-6);
}

// patch_embed: sums of up to 768 products of O(1) values in the same order as the reference.
const PATCH_BOUND: Bound = Bound {
    nse: 1e-11,
    max_abs: 1e-4,
};

#[test]
fn patch_embed_matches_cpu_reference() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(14);
        let mut errs = Vec::new();
        // (n, h, w, p, d): tiny model, a 1x1 patch, partial border patches, d = workgroup +- 1, full size.
        let cases: &[(usize, usize, usize, usize, usize)] = &[
            (6, 64, 64, 8, 48),
            (1, 1, 1, 1, 1),
            (2, 13, 17, 4, 13),
            (1, 48, 32, 16, 255),
            (3, 32, 48, 16, 257),
            (1, 320, 320, 16, 768),
        ];
        for &(n, h, w, p, d) in cases {
            let img = random(&mut rng, n * 3 * h * w, -1.0, 1.0);
            let wt = random(&mut rng, d * 3 * p * p, -0.1, 0.1);
            let bias = random(&mut rng, d, -0.5, 0.5);
            let it = input(gpu, &b, "img", &[n, 3, h, w], &img);
            let wtt = input(gpu, &b, "patch w", &[d, 3, p, p], &wt);
            let bt = input(gpu, &b, "patch b", &[d], &bias);
            let tokens = (h / p) * (w / p);
            let out = output(gpu, &b, "patch out", &[n, tokens, d]);
            let mut rec = gpu.record("patch_embed test");
            kernels::patch_embed::patch_embed(&mut rec, &it, &wtt, &bt, &out).unwrap();
            rec.submit().unwrap();
            let what = format!("patch_embed n {n} {h}x{w} p {p} d {d}");
            let want = cpu::patch_embed::patch_embed(&img, &wt, &bias, n, h, w, p, d);
            errs.push(compare(&what, &read(&out, &what), &want, PATCH_BOUND));
        }
        report("patch_embed", &errs);
    });
}

// conv_transpose: sums of up to 1024 products of O(1) values, same order as the reference.
const CONV_T_BOUND: Bound = Bound {
    nse: 1e-11,
    max_abs: 1e-4,
};

#[test]
fn conv_transpose_matches_cpu_reference() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(15);
        let mut errs = Vec::new();
        // (n, h, w, cin, cout): 1, primes, lanes +- 1 (cout*4 = 64 +- 4), tiny model, full size (one plane).
        let cases: &[(usize, usize, usize, usize, usize)] = &[
            (1, 1, 1, 1, 1),
            (2, 3, 5, 13, 17),
            (1, 4, 4, 63, 15),
            (1, 4, 4, 65, 16),
            (3, 4, 4, 64, 8),
            (1, 32, 32, 1024, 80),
        ];
        for &(n, h, w, cin, cout) in cases {
            let x = random(&mut rng, n * h * w * cin, -1.0, 1.0);
            let wt = random(&mut rng, cin * cout * 4, -0.1, 0.1);
            let bias = random(&mut rng, cout, -0.5, 0.5);
            let xt = input(gpu, &b, "convt x", &[n, h * w, cin], &x);
            let wtt = input(gpu, &b, "convt w", &[cin, cout, 2, 2], &wt);
            let bt = input(gpu, &b, "convt b", &[cout], &bias);
            let out = output(gpu, &b, "convt out", &[n, cout, 2 * h, 2 * w]);
            let mut rec = gpu.record("conv_transpose test");
            kernels::conv_transpose::conv_transpose2x2(&mut rec, &xt, &wtt, &bt, &out).unwrap();
            rec.submit().unwrap();
            let what = format!("conv_transpose n {n} {h}x{w} cin {cin} cout {cout}");
            let want = cpu::conv_transpose::conv_transpose2x2(&x, &wt, &bias, n, h, w, cin, cout);
            errs.push(compare(&what, &read(&out, &what), &want, CONV_T_BOUND));
        }
        report("conv_transpose", &errs);
    });
}

// pos_resize: 16 taps with the same f32 formulas as the reference.
const POS_BOUND: Bound = Bound {
    nse: 1e-12,
    max_abs: 1e-5,
};

#[test]
fn pos_resize_matches_cpu_reference() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(16);
        let mut errs = Vec::new();
        // (n0, n, d): a single position, tiny model, full model, a prime and a shrink.
        for &(n0, n, d) in &[
            (1usize, 1usize, 1usize),
            (4, 8, 48),
            (14, 20, 768),
            (5, 13, 7),
            (7, 3, 5),
        ] {
            let table = random(&mut rng, n0 * n0 * d, -1.0, 1.0);
            let tt = input(gpu, &b, "pos table", &[n0 * n0, d], &table);
            let out = output(gpu, &b, "pos out", &[n * n, d]);
            let mut rec = gpu.record("pos_resize test");
            kernels::pos_resize::pos_resize(&mut rec, &tt, 0, &out, 0).unwrap();
            rec.submit().unwrap();
            let what = format!("pos_resize {n0} -> {n} d {d}");
            let want = cpu::pos_resize::resize_pos_table(&table, n0, n, d);
            errs.push(compare(&what, &read(&out, &what), &want, POS_BOUND));
        }
        report("pos_resize", &errs);
    });
}

/// Largest |got - want| relative to the largest |want|.
fn rel_max(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    got.iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0, f32::max)
        / scale
}

#[test]
fn pos_resize_matches_golden_interpolated_table() {
    let weights = Golden::open("slrm_tiny/weights.safetensors");
    let case = Golden::open("slrm_tiny/case.safetensors");
    let table = weights.f32("encoder.model.embeddings.position_embeddings");
    let golden = case.f32("enc_pos_embed_interp");
    let d = 48;
    assert_eq!(
        weights.shape("encoder.model.embeddings.position_embeddings"),
        [1, 17, d]
    );
    assert_eq!(case.shape("enc_pos_embed_interp"), [1, 65, d]);
    // The cls slot is kept as is; the 4x4 patch table becomes 8x8.
    assert_eq!(&golden[..d], &table[..d], "cls position embedding");
    let cpu_out = cpu::pos_resize::resize_pos_table(&table[d..], 4, 8, d);
    let e_cpu = rel_max(&cpu_out, &golden[d..]);
    println!("pos_resize golden: CPU reference max relative error {e_cpu:.3e}");
    assert!(e_cpu <= 1e-5, "CPU reference vs golden: {e_cpu:.3e}");
    with_gpu(|gpu| {
        let b = budget();
        let tt = input(gpu, &b, "pos table", &[1, 17, d], &table);
        let out = output(gpu, &b, "pos out", &[1, 65, d]);
        let mut rec = gpu.record("pos_resize golden");
        kernels::pos_resize::pos_resize(&mut rec, &tt, 1, &out, 1).unwrap();
        rec.submit().unwrap();
        let got = read(&out, "pos_resize golden");
        // Row 0 (cls) is the caller's: the kernel must leave it alone.
        assert!(
            got[..d].iter().all(|v| v.to_bits() == GUARD_WORD),
            "cls row written"
        );
        let e_gpu = rel_max(&got[d..], &golden[d..]);
        println!("pos_resize golden: GPU max relative error {e_gpu:.3e}");
        assert!(e_gpu <= 1e-5, "GPU vs golden: {e_gpu:.3e}");
    });
}

#[test]
fn patch_embed_matches_golden_projection() {
    let weights = Golden::open("slrm_tiny/weights.safetensors");
    let case = Golden::open("slrm_tiny/case.safetensors");
    let pix = case.f32("enc_pixel_values");
    let w = weights.f32("encoder.model.embeddings.patch_embeddings.projection.weight");
    let bias = weights.f32("encoder.model.embeddings.patch_embeddings.projection.bias");
    let golden = case.f32("enc_patch_proj");
    let cpu_out = cpu::patch_embed::patch_embed(&pix, &w, &bias, 6, 64, 64, 8, 48);
    let e_cpu = rel_max(&cpu_out, &golden);
    println!("patch_embed golden: CPU reference max relative error {e_cpu:.3e}");
    assert!(e_cpu <= 1e-5, "CPU reference vs golden: {e_cpu:.3e}");
    with_gpu(|gpu| {
        let b = budget();
        let it = input(gpu, &b, "pixels", &[6, 3, 64, 64], &pix);
        let wt = input(gpu, &b, "patch w", &[48, 3, 8, 8], &w);
        let bt = input(gpu, &b, "patch b", &[48], &bias);
        let out = output(gpu, &b, "patch out", &[6, 64, 48]);
        let mut rec = gpu.record("patch_embed golden");
        kernels::patch_embed::patch_embed(&mut rec, &it, &wt, &bt, &out).unwrap();
        rec.submit().unwrap();
        let e_gpu = rel_max(&read(&out, "patch_embed golden"), &golden);
        println!("patch_embed golden: GPU max relative error {e_gpu:.3e}");
        assert!(e_gpu <= 1e-5, "GPU vs golden: {e_gpu:.3e}");
    });
}

// triplane_sample: 4 taps, weights products of two f32 fractions.
const TRIPLANE_BOUND: Bound = Bound {
    nse: 1e-12,
    max_abs: 1e-5,
};

#[test]
fn triplane_sample_matches_cpu_reference_inside_and_outside_the_box() {
    with_gpu(|gpu| {
        let b = budget();
        let mut rng = Rng(17);
        let mut errs = Vec::new();
        for &c in &[1usize, 8, 80] {
            for &r in &[1usize, 8, 13, 64] {
                for &m in &[1usize, 13, 257, 4001] {
                    let planes = random(&mut rng, 3 * c * r * r, -1.0, 1.0);
                    // Points reach past the box (zero padding) like the FlexiCubes grid's |z| = 1.05.
                    let mut points: Vec<[f32; 3]> = (0..m)
                        .map(|_| {
                            [
                                rng.uniform(-1.3, 1.3),
                                rng.uniform(-1.3, 1.3),
                                rng.uniform(-1.3, 1.3),
                            ]
                        })
                        .collect();
                    let special = [
                        [1.0, -1.0, 0.0],
                        [-1.0, 1.0, 1.0],
                        [10.0, -10.0, 0.5],
                        [0.0, 0.0, -1e30],
                    ];
                    for (i, p) in special.iter().enumerate() {
                        if i < m {
                            points[m - 1 - i] = *p;
                        }
                    }
                    let flat: Vec<f32> = points.iter().flatten().copied().collect();
                    let pt = input(gpu, &b, "planes", &[3, c, r, r], &planes);
                    let qt = input(gpu, &b, "points", &[m, 3], &flat);
                    let out = output(gpu, &b, "features", &[m, 3 * c]);
                    let mut rec = gpu.record("triplane_sample test");
                    kernels::triplane_sample::triplane_sample(&mut rec, &pt, &qt, &out).unwrap();
                    rec.submit().unwrap();
                    let what = format!("triplane_sample c {c} r {r} m {m}");
                    let want = cpu::triplane_sample::sample_triplanes(&planes, c, r, &points);
                    errs.push(compare(&what, &read(&out, &what), &want, TRIPLANE_BOUND));
                }
            }
        }
        report("triplane_sample", &errs);
    });
}

#[test]
fn triplane_sample_matches_golden_decoder_input() {
    let case = Golden::open("slrm_tiny/case.safetensors");
    let planes = case.f32("planes");
    let points = case.rows::<3>("points");
    let golden = case.f32("points_decoder_input");
    let cpu_out = cpu::triplane_sample::sample_triplanes(&planes, 8, 8, &points);
    let e_cpu = rel_max(&cpu_out, &golden);
    println!("triplane_sample golden: CPU reference max relative error {e_cpu:.3e}");
    assert!(e_cpu <= 1e-5, "CPU reference vs golden: {e_cpu:.3e}");
    with_gpu(|gpu| {
        let b = budget();
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        let pt = input(gpu, &b, "planes", &[1, 3, 8, 8, 8], &planes);
        let qt = input(gpu, &b, "points", &[points.len(), 3], &flat);
        let out = output(gpu, &b, "features", &[points.len(), 24]);
        let mut rec = gpu.record("triplane_sample golden");
        kernels::triplane_sample::triplane_sample(&mut rec, &pt, &qt, &out).unwrap();
        rec.submit().unwrap();
        let e_gpu = rel_max(&read(&out, "triplane_sample golden"), &golden);
        println!("triplane_sample golden: GPU max relative error {e_gpu:.3e}");
        assert!(e_gpu <= 1e-5, "GPU vs golden: {e_gpu:.3e}");
    });
}

#[test]
fn conv_transpose_matches_golden_triplanes() {
    let weights = Golden::open("slrm_tiny/weights.safetensors");
    let case = Golden::open("slrm_tiny/case.safetensors");
    // The final-LN tokens [1, 3*4*4, 64] are, plane by plane, the kernel's [3, 16, 64] input.
    let x = case.f32("tr_norm_out");
    let w = weights.f32("transformer.deconv.weight");
    let bias = weights.f32("transformer.deconv.bias");
    let golden = case.f32("tr_deconv_out");
    let cpu_out = cpu::conv_transpose::conv_transpose2x2(&x, &w, &bias, 3, 4, 4, 64, 8);
    let e_cpu = rel_max(&cpu_out, &golden);
    println!("conv_transpose golden: CPU reference max relative error {e_cpu:.3e}");
    assert!(e_cpu <= 1e-5, "CPU reference vs golden: {e_cpu:.3e}");
    with_gpu(|gpu| {
        let b = budget();
        let xt = input(gpu, &b, "tokens", &[3, 16, 64], &x);
        let wt = input(gpu, &b, "deconv w", &[64, 8, 2, 2], &w);
        let bt = input(gpu, &b, "deconv b", &[8], &bias);
        let out = output(gpu, &b, "planes", &[3, 8, 8, 8]);
        let mut rec = gpu.record("conv_transpose golden");
        kernels::conv_transpose::conv_transpose2x2(&mut rec, &xt, &wt, &bt, &out).unwrap();
        rec.submit().unwrap();
        let e_gpu = rel_max(&read(&out, "conv_transpose golden"), &golden);
        println!("conv_transpose golden: GPU max relative error {e_gpu:.3e}");
        assert!(e_gpu <= 1e-5, "GPU vs golden: {e_gpu:.3e}");
    });
}
