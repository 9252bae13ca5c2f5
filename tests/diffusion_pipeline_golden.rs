//! The two diffusion pipelines end to end against the original code's runs, with the golden noise draws:
//! the multi-view pipeline (`golden/mv_tiny`: CLIP, VAE latents, every level's class labels, every step's
//! UNet input/output, guidance, variance noise and latents, the final latents and decoded images of 3
//! levels x 3 DDIM steps) and the canonicalization pipeline (`golden/canon_tiny`).
//!
//! Error measure: relative L2 error `||got - want|| / ||want||` per tensor (f64) and the largest absolute
//! difference over the tensor's largest magnitude.

mod support;

use std::path::PathBuf;
use stdgen::nn::diffusion::{Draws, MultiviewPipeline, SamplerOptions};
use stdgen::nn::Trace;
use support::gpu::with_gpu;
use support::{golden_path, rel_err, Golden};

/// Relative L2 bound per tensor, as issue 7 asks. Measured on lavapipe (`--nocapture`, worst last): 7.7e-6
/// over the 134 multi-view tensors (`pipe_level2_step2_noise_pred_cfg`: the error grows over the 3 steps
/// through guidance 3), 3.0e-6 over the 103 canonicalization tensors (`step0_ref_dict_11`).
const REL_TOL: f64 = 1e-4;
/// Largest absolute difference over the tensor's largest magnitude.
const MAX_ABS_TOL: f32 = 1e-4;

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Every golden tensor starting with one of `prefixes` (except `skip`) must be traced and match; returns
/// how many were compared and the worst relative error.
fn check_all(trace: &Trace, g: &Golden, prefixes: &[&str], skip: &[&str]) -> (usize, f64) {
    let mut worst = (0.0f64, String::new());
    let mut count = 0;
    for name in g.names() {
        if !prefixes.iter().any(|p| name.starts_with(p)) || skip.contains(&name.as_str()) {
            continue;
        }
        let got = trace
            .get(&name)
            .unwrap_or_else(|| panic!("{name}: not traced"));
        let gs = g.shape(&name);
        assert_eq!(
            got.shape.iter().product::<usize>(),
            gs.iter().product::<usize>(),
            "{name}: shape {:?} vs golden {gs:?}",
            got.shape
        );
        let want = g.f32(&name);
        let e = rel_err(&name, &got.data, &want);
        let peak = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let abs = max_abs(&got.data, &want);
        println!("{name:40} rel {e:.2e}  max abs {abs:.2e} (peak {peak:.2e})");
        assert!(
            e <= REL_TOL,
            "{name}: relative error {e:.3e} > {REL_TOL:.0e}"
        );
        assert!(
            abs <= MAX_ABS_TOL * peak.max(1e-6),
            "{name}: max abs {abs:.3e} > {MAX_ABS_TOL:.0e} x peak {peak:.3e}"
        );
        count += 1;
        if e > worst.0 {
            worst = (e, name);
        }
    }
    println!("{count} tensors; worst rel {:.2e} ({})", worst.0, worst.1);
    (count, worst.0)
}

#[test]
fn multiview_pipeline_matches_the_golden_run_through_every_step() {
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let pipe = MultiviewPipeline::load(gpu, &PathBuf::from(golden_path("mv_tiny"))).unwrap();
        let image = g.f32("cond_image");
        let shape: [usize; 4] = g.shape("cond_image").try_into().unwrap();
        let prompts = g.f32("pipe_prompt_embeds");
        let lookup = |name: &str| -> Option<Vec<f32>> {
            g.names().iter().any(|n| n == name).then(|| g.f32(name))
        };
        let mut draws = Draws::Named(&lookup);
        let opts = SamplerOptions {
            steps: 3,
            guidance: 3.0,
            eta: 1.0,
        };
        let mut steps = Vec::new();
        let mut progress = |d: usize, t: usize| {
            steps.push((d, t));
            true
        };
        let mut trace = Trace::default();
        let out = pipe
            .run(
                &image,
                shape,
                Some(&prompts),
                &[0, 1, 2],
                &opts,
                &mut draws,
                &mut progress,
                Some(&mut trace),
            )
            .unwrap();
        assert_eq!(steps, (1..=9).map(|d| (d, 9)).collect::<Vec<_>>());
        assert_eq!(out.len(), 3);
        let (count, _) = check_all(
            &trace,
            &g,
            &[
                "pipe_",
                "clip_",
                "unet_",
                "vae_enc",
                "vae_moments",
                "vae_latent",
            ],
            &[
                "pipe_timesteps",
                "pipe_prompt_embeds",
                "unet_timestep",
                "unet_conv_in_input",
                "unet_tr_proj_out",
            ],
        );
        assert!(count >= 130, "only {count} tensors compared");
        support::gpu::assert_no_validation_messages(gpu);
    });
}

#[test]
fn canonicalization_pipeline_matches_the_golden_run_through_every_step() {
    use stdgen::nn::diffusion::CanonicalizePipeline;
    with_gpu(|gpu| {
        let g = Golden::open("canon_tiny/case.safetensors");
        let pipe = CanonicalizePipeline::with_text_context(
            gpu,
            &PathBuf::from(golden_path("canon_tiny")),
            g.f32("text_embeddings_cfg"),
        )
        .unwrap();
        let image = g.f32("image");
        let shape: [usize; 4] = g.shape("image").try_into().unwrap();
        let lookup = |name: &str| -> Option<Vec<f32>> {
            g.names().iter().any(|n| n == name).then(|| g.f32(name))
        };
        let mut draws = Draws::Named(&lookup);
        let opts = SamplerOptions {
            steps: 3,
            guidance: 5.0,
            eta: 0.0,
        };
        let mut calls = 0;
        let mut progress = |_: usize, _: usize| {
            calls += 1;
            true
        };
        let mut trace = Trace::default();
        let out = pipe
            .run(
                &image,
                shape,
                &opts,
                &mut draws,
                &mut progress,
                Some(&mut trace),
            )
            .unwrap();
        assert_eq!(calls, 3);
        assert_eq!(out.len(), image.len());
        let (count, _) = check_all(
            &trace,
            &g,
            &[
                "step",
                "final_",
                "output_",
                "clip_",
                "ref_",
                "unet_",
                "vae_",
                "image_emb",
                "init_",
                "text_emb",
            ],
            &["unet_timestep"],
        );
        assert!(count > 100, "only {count} tensors compared");
        // Cancelling between steps: the callback's false stops the run with a named error.
        let mut draws = Draws::Named(&lookup);
        let mut stop = |d: usize, _: usize| d < 2;
        let err = pipe
            .run(&image, shape, &opts, &mut draws, &mut stop, None)
            .unwrap_err();
        assert!(matches!(err, stdgen::Error::Cancelled), "{err:?}");
        support::gpu::assert_no_validation_messages(gpu);
    });
}
