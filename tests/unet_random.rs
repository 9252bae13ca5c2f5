//! `UNet::random`: a UNet of a config with deterministic random weights, built by the same walk as
//! `UNet::load` (the benchmark's full-size UNets come from it). With the tiny golden configs: every tensor
//! of the config's layout is uploaded (device bytes = 4 x the layout's values, as for the loaded
//! checkpoint, up to the buffers' rounding), one forward gives finite outputs of the right shapes with GPU time under every per-block
//! stage, the weights are a function of the seed, and the roles are checked as `load` checks them.

mod support;

use std::path::PathBuf;
use stdgen::nn::diffusion::unet::{
    ForwardStats, STAGE, STAGE_DOWN, STAGE_MID, STAGE_POSE, STAGE_UP,
};
use stdgen::nn::diffusion::{RefMode, UNet, UNetConfig, UNetInput, UNetRole};
use support::golden_path;
use support::gpu::with_gpu;

fn dir(rel: &str) -> PathBuf {
    PathBuf::from(golden_path(rel))
}

/// f32 bytes of every tensor in `cfg`'s layout with pose regressors of width `regress`.
fn layout_bytes(cfg: &UNetConfig, regress: usize) -> u64 {
    cfg.expected_layout(regress)
        .iter()
        .map(|(_, s)| 4 * s.iter().product::<usize>() as u64)
        .sum()
}

/// Deterministic inputs in [-1, 1).
fn values(n: usize, salt: usize) -> Vec<f32> {
    (0..n)
        .map(|i| ((i * 7919 + salt * 104729) % 2001) as f32 / 1000.0 - 1.0)
        .collect()
}

/// One multi-view forward: 12 rows (one object, normal + colour, 6 views) at 16x16.
fn mv_forward(unet: &UNet, stats: &mut ForwardStats) -> (Vec<f32>, Vec<f32>) {
    let cfg = unet.config();
    let (n, h, w) = (12, 16, 16);
    let sample = values(n * cfg.in_channels * h * w, 1);
    let context = values(n * 77 * cfg.cross_attention_dim, 2);
    let labels = values(n * cfg.class_input.unwrap(), 3);
    let out = unet
        .forward_timed(
            &UNetInput {
                sample: &sample,
                shape: [n, cfg.in_channels, h, w],
                timestep: 500.0,
                context: &context,
                context_len: 77,
                class_labels: Some(&labels),
            },
            &RefMode::None,
            None,
            stats,
        )
        .unwrap();
    assert_eq!(out.sample.len(), n * cfg.out_channels * h * w);
    assert_eq!(out.pose.len(), 2, "one object: elevation and focal");
    (out.sample, out.pose)
}

#[test]
fn random_multiview_unet_builds_the_config_layout_and_runs() {
    with_gpu(|gpu| {
        let cfg = UNetConfig::from_dir(&dir("mv_tiny/unet")).unwrap();
        let unet = UNet::random(gpu, &cfg, UNetRole::Full, 7).unwrap();
        assert_eq!(unet.config(), &cfg);
        // The same walk as `load`: the random UNet's regressors have the original's width (1280), the
        // tiny checkpoint's 48, and nothing else differs (buffers round small tensors up alike).
        let loaded = UNet::load(gpu, &dir("mv_tiny/unet"), UNetRole::Full).unwrap();
        assert_eq!(
            unet.weight_bytes() - loaded.weight_bytes(),
            layout_bytes(&cfg, 1280) - layout_bytes(&cfg, 48)
        );
        let slack = loaded.weight_bytes() - layout_bytes(&cfg, 48);
        assert!(slack < 1024, "{slack} bytes over the layout");

        let mut stats = ForwardStats::default();
        let (sample, pose) = mv_forward(&unet, &mut stats);
        assert!(sample.iter().chain(&pose).all(|v| v.is_finite()));
        let spread = sample.iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(spread > 0.0, "all-zero output");
        // Every block reports under its own stage, all under the STAGE prefix, and declares FLOPs.
        let mut want: Vec<&str> = STAGE_DOWN[..4].to_vec();
        want.extend([STAGE_MID, STAGE_POSE]);
        want.extend(&STAGE_UP[..4]);
        for s in &want {
            let t = stats
                .stages
                .iter()
                .find(|x| x.0 == *s)
                .unwrap_or_else(|| panic!("no stage {s}"));
            assert!(t.1.dispatches > 0, "{s}: no dispatches");
            assert!(
                t.1.flops.iter().map(|f| f.1).sum::<u64>() > 0,
                "{s}: no FLOPs"
            );
        }
        assert!(stats.stages.iter().all(|s| s.0.starts_with(STAGE)));

        // The weights are a function of the seed.
        let same = UNet::random(gpu, &cfg, UNetRole::Full, 7).unwrap();
        let other = UNet::random(gpu, &cfg, UNetRole::Full, 8).unwrap();
        let (s2, p2) = mv_forward(&same, &mut ForwardStats::default());
        assert_eq!((&sample, &pose), (&s2, &p2), "same seed, different output");
        let (s3, _) = mv_forward(&other, &mut ForwardStats::default());
        assert_ne!(sample, s3, "another seed gave the same output");
        support::gpu::assert_no_validation_messages(gpu);
    });
}

#[test]
fn random_reference_unet_stores_every_transformer_input() {
    with_gpu(|gpu| {
        let cfg = UNetConfig::from_dir(&dir("canon_tiny/ref_unet")).unwrap();
        let unet = UNet::random(gpu, &cfg, UNetRole::Reference, 1).unwrap();
        let loaded = UNet::load(gpu, &dir("canon_tiny/ref_unet"), UNetRole::Reference).unwrap();
        assert_eq!(unet.weight_bytes(), loaded.weight_bytes());
        let (n, h, w) = (2, 16, 8);
        let sample = values(n * cfg.in_channels * h * w, 4);
        let context = values(n * 77 * cfg.cross_attention_dim, 5);
        let out = unet
            .forward(
                &UNetInput {
                    sample: &sample,
                    shape: [n, cfg.in_channels, h, w],
                    timestep: 10.0,
                    context: &context,
                    context_len: 77,
                    class_labels: None,
                },
                &RefMode::Write,
                None,
            )
            .unwrap();
        assert!(out.sample.is_empty());
        assert_eq!(out.reference.len(), unet.reference_count());
        for r in &out.reference {
            assert!(r.to_vec().unwrap().iter().all(|v| v.is_finite()));
        }
        // A multi-view config cannot be the reference UNet, as for `load`.
        let mv = UNetConfig::from_dir(&dir("mv_tiny/unet")).unwrap();
        let e = UNet::random(gpu, &mv, UNetRole::Reference, 1)
            .err()
            .expect("a multi-view reference UNet was built")
            .to_string();
        assert!(e.contains("random UNet") && e.contains("reference"), "{e}");
        support::gpu::assert_no_validation_messages(gpu);
    });
}
