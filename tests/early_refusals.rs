//! Requests that cannot succeed are refused before the expensive work: a view folder that does not exist
//! is named as such (not counted as "1 view"), before the weights are loaded; and an extraction the budget
//! or the device cannot hold is refused before the network runs.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use stdgen::extract::Stage;
use stdgen::pipeline::{self, GenerateOptions};
use stdgen::Error;
use support::golden_path;
use support::gpu::with_gpu;

fn converted_tiny(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let weights = dir.join("tiny.safetensors");
    let cfg = stdgen::nn::config::ModelConfig::from_config_file(
        golden_path("slrm_tiny/config.json").as_ref(),
    )
    .unwrap();
    stdgen::nn::convert::convert(
        golden_path("slrm_tiny/weights.pth").as_ref(),
        &weights,
        &stdgen::nn::convert::ConvertOptions {
            config: Some(cfg),
            ..Default::default()
        },
    )
    .unwrap();
    weights
}

#[test]
fn missing_view_folder_is_named_before_the_model_loads() {
    let dir = std::env::temp_dir().join(format!("stdgen-early-{}", std::process::id()));
    let weights = converted_tiny(&dir);
    let out = dir.join("never.glb");
    let missing = dir.join("no-such-views");
    for views in [vec![missing.clone()], vec![missing.clone(); 6]] {
        let r = Command::new(env!("CARGO_BIN_EXE_stdgen"))
            .args(["generate", "--grid", "16x16x24", "--out"])
            .arg(&out)
            .arg("--model")
            .arg(&weights)
            .arg("--views")
            .args(&views)
            .env("STDGEN_VALIDATION", "0")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(
            r.status.code(),
            Some(1),
            "i/o error exit code; stderr:\n{err}"
        );
        assert!(
            err.contains(&missing.display().to_string()) && err.contains("does not exist"),
            "the message names the missing path:\n{err}"
        );
        assert!(!err.contains("input views given"), "{err}");
        assert!(
            !err.contains("loaded"),
            "refused before loading the weights:\n{err}"
        );
        assert!(!out.exists());
    }
    // Five of six views: the count is refused before the weights are loaded too.
    let v0 = dir.join("0.png");
    image::RgbImage::new(8, 8).save(&v0).unwrap();
    let r = Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(["generate", "--out"])
        .arg(&out)
        .arg("--model")
        .arg(&weights)
        .arg("--views")
        .args(vec![v0; 5])
        .env("STDGEN_VALIDATION", "0")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("5 input views given"), "{err}");
    assert!(!err.contains("loaded"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dense_extraction_over_budget_is_refused_before_the_network_runs() {
    let dir = std::env::temp_dir().join(format!("stdgen-early-lib-{}", std::process::id()));
    let weights = converted_tiny(&dir);
    with_gpu(|gpu| {
        let model = pipeline::load_model(gpu, &weights, None).unwrap();
        let s = model.config().input_image_size;
        let views = vec![0.5f32; 6 * 3 * s * s];
        let mut network_steps = 0;
        let opts = GenerateOptions {
            grid: [128, 128, 192],
            coarse_to_fine: false,
            memory_budget: 64 << 20,
            ..Default::default()
        };
        let e = pipeline::generate_from_views(gpu, &model, &views, &opts, &mut |stage, _| {
            network_steps += u32::from(stage == Stage::Network);
            true
        })
        .unwrap_err();
        assert!(matches!(e, Error::OverBudget(_)), "{e}");
        assert!(e.message().contains("128x128x192"), "{e}");
        assert_eq!(network_steps, 0, "the network ran before the refusal");
    });
    let _ = std::fs::remove_dir_all(&dir);
}
