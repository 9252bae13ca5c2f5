//! StdGEN's `UNetMV2DConditionModel` on the GPU against the original code's runs: the multi-view UNet
//! (`golden/mv_tiny`, level 0 step 0: every `unet_*` intermediate — embeddings, each down block's skips,
//! the traced transformer's sub-blocks (joint, row-wise, cross attention, GEGLU), the mid block, the pose
//! regressors and camera embedding, each up block, the output) and the canonicalization reference and main
//! UNets (`golden/canon_tiny`: the reference UNet's 16 stored `LN1 x`, then the main UNet reading them).
//!
//! Error measure: relative L2 error `||got - want|| / ||want||` per tensor (f64) and the largest absolute
//! difference over the tensor's largest magnitude. The golden data were computed by torch in f32 on a CPU;
//! the GPU sums in f32 in another order.

mod support;

use std::path::PathBuf;
use stdgen::nn::diffusion::{RefMode, UNet, UNetInput, UNetRole};
use stdgen::nn::Trace;
use support::gpu::with_gpu;
use support::{golden_path, rel_err, Golden};

/// Relative L2 bound per intermediate, an order under the 1e-4 issue 7 asks for. Measured on lavapipe
/// (`--nocapture`): worst 1.3e-6 (multi-view, `unet_focal_pred_per_view`), 1.6e-6 (canonicalization,
/// `step0_ref_dict_11`).
const REL_TOL: f64 = 1e-5;
/// Largest absolute difference over the tensor's largest magnitude. Measured: worst 3.3e-6.
const MAX_ABS_TOL: f32 = 2e-5;

fn dir(rel: &str) -> PathBuf {
    PathBuf::from(golden_path(rel))
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Compares `got` (shape, values) with the golden tensor `name`; returns the relative error.
fn check_one(g: &Golden, name: &str, shape: &[usize], got: &[f32]) -> f64 {
    assert_eq!(shape, g.shape(name).as_slice(), "{name}: shape");
    let want = g.f32(name);
    let e = rel_err(name, got, &want);
    let peak = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let abs = max_abs(got, &want);
    println!(
        "{name:32} rel {e:.2e}  max abs {abs:.2e} (peak {peak:.2e}, ratio {:.2e})",
        abs / peak
    );
    assert!(
        e <= REL_TOL,
        "{name}: relative error {e:.3e} > {REL_TOL:.0e}"
    );
    assert!(
        abs <= MAX_ABS_TOL * peak,
        "{name}: max abs {abs:.3e} > {MAX_ABS_TOL:.0e} x peak {peak:.3e}"
    );
    e
}

/// Every golden tensor whose name starts with `prefix`, except `skip`, must be in the trace and match.
/// `min` guards against a prefix that silently matches little.
fn check_all(trace: &Trace, g: &Golden, prefix: &str, skip: &[&str], min: usize) -> f64 {
    let mut worst = (0.0f64, String::new());
    let mut count = 0;
    for name in g.names() {
        if !name.starts_with(prefix) || skip.contains(&name.as_str()) {
            continue;
        }
        let got = trace
            .get(&name)
            .unwrap_or_else(|| panic!("{name}: not traced"));
        let e = check_one(g, &name, &got.shape, &got.data);
        count += 1;
        if e > worst.0 {
            worst = (e, name.clone());
        }
    }
    println!(
        "{count} {prefix}* tensors; worst rel {:.2e} ({})",
        worst.0, worst.1
    );
    assert!(count >= min, "only {count} {prefix}* tensors compared");
    worst.0
}

/// The 24-row context `[n, n, c, c]` from the 12 prompt rows (normal views, then colour views).
fn cfg_context(prompt: &[f32], views: usize) -> Vec<f32> {
    let row = prompt.len() / (2 * views);
    let (normal, color) = prompt.split_at(views * row);
    [normal, normal, color, color].concat()
}

#[test]
fn multiview_unet_matches_every_golden_intermediate() {
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let unet = UNet::load(gpu, &dir("mv_tiny/unet"), UNetRole::Full).unwrap();
        let sample = g.f32("unet_conv_in_input");
        let shape: [usize; 4] = g.shape("unet_conv_in_input").try_into().unwrap();
        let context = cfg_context(&g.f32("pipe_prompt_embeds"), 6);
        let labels = g.f32("pipe_level0_class_labels");
        let t = g.i64("unet_timestep")[0] as f32;
        let input = UNetInput {
            sample: &sample,
            shape,
            timestep: t,
            context: &context,
            context_len: 77,
            class_labels: Some(&labels),
        };
        let mut trace = Trace::default();
        let out = unet
            .forward(&input, &RefMode::None, Some(&mut trace))
            .unwrap();
        // unet_tr_proj_out is the token-form proj_out before the residual; unet_tr_out checks it.
        check_all(
            &trace,
            &g,
            "unet_",
            &["unet_timestep", "unet_conv_in_input", "unet_tr_proj_out"],
            43,
        );
        check_one(
            &g,
            "unet_conv_out",
            &shape_of(&g, "unet_conv_out"),
            &out.sample,
        );
        check_one(&g, "pipe_level0_step0_pose_pred", &[2, 2], &out.pose);
        support::gpu::assert_no_validation_messages(gpu);
    });
}

fn shape_of(g: &Golden, name: &str) -> Vec<usize> {
    g.shape(name)
}

#[test]
fn canonicalization_reference_and_main_unets_match_the_golden_run() {
    with_gpu(|gpu| {
        let g = Golden::open("canon_tiny/case.safetensors");
        let reference = UNet::load(gpu, &dir("canon_tiny/ref_unet"), UNetRole::Reference).unwrap();
        let main = UNet::load(gpu, &dir("canon_tiny/unet"), UNetRole::Full).unwrap();
        let t = g.i64("unet_timestep")[0] as f32;
        // [2, 4, 1, h, w] -> (b f) c h w with f = 1: the same values as [2, 4, h, w].
        let s5 = g.shape("step0_ref_input");
        let shape = [s5[0], s5[1], s5[3], s5[4]];
        let ref_in = g.f32("step0_ref_input");
        let text = g.f32("text_embeddings_cfg");
        let mut trace = Trace::default();
        let stored = reference
            .forward(
                &UNetInput {
                    sample: &ref_in,
                    shape,
                    timestep: t,
                    context: &text,
                    context_len: 77,
                    class_labels: None,
                },
                &RefMode::Write,
                Some(&mut trace),
            )
            .unwrap();
        assert!(stored.sample.is_empty(), "the reference UNet has no output");
        check_all(&trace, &g, "ref_", &[], 19);
        assert_eq!(stored.reference.len(), 16, "ref_dict entries");
        for (i, r) in stored.reference.iter().enumerate() {
            let name = format!("step0_ref_dict_{i:02}");
            check_one(&g, &name, &r.shape, &r.to_vec().unwrap());
        }
        let sample = g.f32("step0_unet_input");
        let image = g.f32("image_embeddings_cfg");
        let mut trace = Trace::default();
        let out = main
            .forward(
                &UNetInput {
                    sample: &sample,
                    shape,
                    timestep: t,
                    context: &image,
                    context_len: 1,
                    class_labels: None,
                },
                &RefMode::Read(&stored.reference),
                Some(&mut trace),
            )
            .unwrap();
        check_all(&trace, &g, "unet_", &["unet_timestep"], 30);
        check_one(&g, "step0_unet_out", &[2, 4, 16, 8], &out.sample);
        assert!(out.pose.is_empty());
        // Without the reference tokens the main UNet is a different function: the stored tensors matter.
        let mut empty_ref = Vec::new();
        for r in &stored.reference {
            let z = stdgen::gpu::Tensor::from_slice(
                gpu,
                &stdgen::gpu::Budget::new(u64::MAX),
                "zero ref",
                &r.shape,
                &vec![0.0; r.numel()],
            )
            .unwrap();
            empty_ref.push(z);
        }
        let other = main
            .forward(
                &UNetInput {
                    sample: &sample,
                    shape,
                    timestep: t,
                    context: &image,
                    context_len: 1,
                    class_labels: None,
                },
                &RefMode::Read(&empty_ref),
                None,
            )
            .unwrap();
        let e = rel_err("zero reference", &other.sample, &g.f32("step0_unet_out"));
        assert!(
            e > 1e-3,
            "zeroed reference tokens changed the output by only {e:.2e}"
        );
        support::gpu::assert_no_validation_messages(gpu);
    });
}

#[test]
fn unet_refusals_name_the_problem() {
    with_gpu(|gpu| {
        let tmp = std::env::temp_dir().join(format!("stdgen-unet-refusals-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).unwrap();
        // Missing folder, missing weights, a config of another class, a multi-view UNet as reference.
        let err = UNet::load(gpu, &tmp.join("nope"), UNetRole::Full)
            .err()
            .unwrap();
        assert!(
            err.message().contains("does not exist"),
            "{}",
            err.message()
        );
        let src = dir("mv_tiny/unet");
        std::fs::copy(src.join("config.json"), tmp.join("config.json")).unwrap();
        let err = UNet::load(gpu, &tmp, UNetRole::Full).err().unwrap();
        assert!(
            err.message()
                .contains("no diffusion_pytorch_model.safetensors"),
            "{}",
            err.message()
        );
        let err = UNet::load(gpu, &src, UNetRole::Reference).err().unwrap();
        assert!(
            err.message().contains("reference UNet"),
            "{}",
            err.message()
        );
        let cfg = std::fs::read_to_string(src.join("config.json")).unwrap();
        std::fs::write(
            tmp.join("config.json"),
            cfg.replace(
                "\"use_linear_projection\": true",
                "\"use_linear_projection\": false",
            ),
        )
        .unwrap();
        let err = UNet::load(gpu, &tmp, UNetRole::Full).err().unwrap();
        assert!(
            err.message().contains("use_linear_projection"),
            "{}",
            err.message()
        );
        // The canonical weights under the multi-view config: the layout check names what differs.
        std::fs::write(tmp.join("config.json"), &cfg).unwrap();
        std::fs::copy(
            dir("canon_tiny/unet").join("diffusion_pytorch_model.safetensors"),
            tmp.join("diffusion_pytorch_model.safetensors"),
        )
        .unwrap();
        let err = UNet::load(gpu, &tmp, UNetRole::Full).err().unwrap();
        let m = err.message();
        assert!(matches!(err, stdgen::Error::WeightMismatch(_)), "{err:?}");
        assert!(m.contains("missing") && m.contains("attn_mv"), "{m}");
        assert!(m.contains("mis-shaped conv_in.weight"), "{m}");
        // Bad inputs: wrong channel count, a batch that is not 2 x views, missing class labels.
        let unet = UNet::load(gpu, &src, UNetRole::Full).unwrap();
        let ctx = vec![0.0; 12 * 77 * 24];
        let labels = vec![0.0; 12 * 1040];
        let sample = vec![0.0; 12 * 8 * 16 * 8];
        let run = |shape: [usize; 4], s: &[f32], labels: Option<&[f32]>, t: f32| {
            let n = shape[0];
            unet.forward(
                &UNetInput {
                    sample: s,
                    shape,
                    timestep: t,
                    context: &ctx[..n * 77 * 24],
                    context_len: 77,
                    class_labels: labels,
                },
                &RefMode::None,
                None,
            )
            .err()
            .unwrap()
            .message()
            .to_string()
        };
        let m = run([12, 4, 16, 8], &sample[..12 * 4 * 128], Some(&labels), 1.0);
        assert!(m.contains("[12, 4, 16, 8]") && m.contains("8"), "{m}");
        let m = run(
            [12, 8, 15, 8],
            &sample[..12 * 8 * 15 * 8],
            Some(&labels),
            1.0,
        );
        assert!(m.contains("multiples of 8"), "{m}");
        let m = run(
            [6, 8, 16, 8],
            &sample[..6 * 8 * 128],
            Some(&labels[..6 * 1040]),
            1.0,
        );
        assert!(m.contains("multiple of 12"), "{m}");
        let m = run([12, 8, 16, 8], &sample, None, 1.0);
        assert!(m.contains("class labels"), "{m}");
        let m = run([12, 8, 16, 8], &sample, Some(&labels), f32::NAN);
        assert!(m.contains("timestep NaN"), "{m}");
        let mut bad = sample.clone();
        bad[77] = f32::INFINITY;
        let m = run([12, 8, 16, 8], &bad, Some(&labels), 1.0);
        assert!(m.contains("index 77"), "{m}");
        let _ = std::fs::remove_dir_all(&tmp);
    });
}

#[test]
fn multiview_unet_with_float16_weights_stays_near_the_golden_output() {
    use stdgen::nn::diffusion::WeightPrecision;
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let dir = dir("mv_tiny/unet");
        let f32w = UNet::load(gpu, &dir, UNetRole::Full).unwrap();
        let f16w = UNet::load_with(gpu, &dir, UNetRole::Full, WeightPrecision::F16).unwrap();
        // Conv and Linear weights halve; biases and norms stay f32.
        let ratio = f16w.weight_bytes() as f64 / f32w.weight_bytes() as f64;
        println!(
            "weights: f32 {} bytes, f16 {} bytes ({ratio:.3})",
            f32w.weight_bytes(),
            f16w.weight_bytes()
        );
        assert!((0.5..0.55).contains(&ratio), "f16/f32 weight bytes {ratio}");
        let sample = g.f32("unet_conv_in_input");
        let shape: [usize; 4] = g.shape("unet_conv_in_input").try_into().unwrap();
        let context = cfg_context(&g.f32("pipe_prompt_embeds"), 6);
        let labels = g.f32("pipe_level0_class_labels");
        let input = UNetInput {
            sample: &sample,
            shape,
            timestep: g.i64("unet_timestep")[0] as f32,
            context: &context,
            context_len: 77,
            class_labels: Some(&labels),
        };
        let out = f16w.forward(&input, &RefMode::None, None).unwrap();
        let e = rel_err("f16 unet_conv_out", &out.sample, &g.f32("unet_conv_out"));
        println!("f16 weights: unet_conv_out rel {e:.2e}");
        // f16 rounding of every weight (2^-11 relative) through the network; measured 7.3e-4 on lavapipe.
        assert!(e < 5e-3 && e > 1e-6, "f16 weights: relative error {e:.3e}");
    });
}
