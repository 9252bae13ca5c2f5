//! `stdgen clip` on the tiny image encoders (`golden/mv_tiny/image_encoder`, `golden/canon_tiny/...`):
//! prints the embedding's shape and norm, writes the embeddings the library computes for the same PNG (bit
//! for bit), close to the golden embeddings of the unquantised image; bad folders, files and options are
//! refused by name with nothing written.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use stdgen::nn::diffusion::clip::{Preprocess, EMBEDS_KEY};
use stdgen::nn::diffusion::latents::read_image;
use stdgen::nn::diffusion::ClipVision;
use support::gpu::with_gpu;
use support::{golden_path, Golden};

fn stdgen() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stdgen"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stdgen-clip-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Writes planar `[3, h, w]` values in [lo, lo + span] as an 8-bit PNG.
fn write_png(path: &Path, x: &[f32], h: usize, w: usize, lo: f32, span: f32) {
    let mut rgb = vec![0u8; 3 * h * w];
    for p in 0..h * w {
        for c in 0..3 {
            rgb[3 * p + c] = ((x[c * h * w + p] - lo) / span * 255.0)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    image::RgbImage::from_raw(w as u32, h as u32, rgb)
        .unwrap()
        .save(path)
        .unwrap();
}

fn read_embeds(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = st.tensor(EMBEDS_KEY).unwrap();
    let v = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (t.shape().to_vec(), v)
}

fn rel_l2(a: &[f32], b: &[f32]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum();
    let den: f64 = b.iter().map(|&y| (y as f64).powi(2)).sum();
    (num / den).sqrt()
}

#[test]
fn clip_cli_encodes_both_golden_pictures() {
    with_gpu(|gpu| {
        // (case, picture tensor, its value range, preprocessing flag and kind)
        for (case, key, lo, span, flag, pre) in [
            (
                "mv_tiny",
                "cond_image",
                -1.0,
                2.0,
                "multiview",
                Preprocess::Multiview,
            ),
            (
                "canon_tiny",
                "image",
                0.0,
                1.0,
                "canonicalize",
                Preprocess::Canonicalize,
            ),
        ] {
            let g = Golden::open(&format!("{case}/case.safetensors"));
            let [_, _, h, w]: [usize; 4] = g.shape(key).try_into().unwrap();
            let png = tmp(&format!("{case}.png"));
            write_png(&png, &g.f32(key), h, w, lo, span);
            let out = tmp(&format!("{case}-embeds.safetensors"));
            let _ = std::fs::remove_file(&out);
            let trace = tmp(&format!("{case}-trace.safetensors"));
            let _ = std::fs::remove_file(&trace);
            let model = golden_path(&format!("{case}/image_encoder"));
            let r = stdgen()
                .args(["clip", "--model", &model, "--image"])
                .arg(&png)
                .arg("--out")
                .arg(&out)
                .args(["--preprocess", flag])
                .arg("--trace")
                .arg(&trace)
                .output()
                .unwrap();
            let stdout = String::from_utf8_lossy(&r.stdout);
            assert!(
                r.status.success(),
                "{case}: {:?}\n{}",
                r.status,
                String::from_utf8_lossy(&r.stderr)
            );
            let want = g.f32("clip_image_embeds");
            let p = want.len();
            let (shape, got) = read_embeds(&out);
            assert_eq!(shape, vec![1, p], "{case}");
            // The library on the same PNG: the same numbers, bit for bit.
            let clip = ClipVision::load(gpu, Path::new(&model)).unwrap();
            let (px, s) = read_image(&png, 1).unwrap();
            let lib = clip.encode_image(&px, s, pre, None).unwrap();
            assert_eq!(got, lib.image_embeds, "{case}: CLI and library differ");
            let norm = got.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt();
            let line = format!("image_embeds [1, {p}] norm {norm:.6}");
            assert!(
                stdout.contains(&line),
                "{case}: stdout {stdout:?}, want {line:?}"
            );
            // 8-bit quantisation of the picture moves the embedding a little, a wrong path a lot.
            let r = rel_l2(&got, &want);
            eprintln!("{case}: CLI embeds vs golden (8-bit PNG) rel L2 {r:e}");
            assert!(r < 2e-2, "{case}: rel L2 {r:e} to the golden embeds");
            // The trace holds every clip_* tensor of the case under its name and shape, and the same
            // embeddings.
            let bytes = std::fs::read(&trace).unwrap();
            let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
            names.sort();
            let mut want_names = vec![
                "clip_embeddings",
                "clip_image_embeds",
                "clip_layer0_out",
                "clip_layer1_out",
                "clip_last_hidden_state",
                "clip_patch_embeds",
                "clip_pixel_values",
                "clip_pooled_post_layernorm",
                "clip_pre_layrnorm",
            ];
            want_names.sort();
            assert_eq!(names, want_names, "{case}: trace names");
            for n in &names {
                // canon_tiny stores neither clip_patch_embeds nor clip_last_hidden_state.
                if case == "mv_tiny"
                    || !["clip_patch_embeds", "clip_last_hidden_state"].contains(&n.as_str())
                {
                    assert_eq!(
                        st.tensor(n).unwrap().shape(),
                        g.shape(n),
                        "{case} {n}: shape"
                    );
                }
            }
            let te: Vec<f32> = st
                .tensor("clip_image_embeds")
                .unwrap()
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                .collect();
            assert_eq!(te, got, "{case}: traced embeds differ from --out");
            let _ = std::fs::remove_file(&out);
            let _ = std::fs::remove_file(&trace);
        }
    });
}

fn refused(args: &[&str], out: &Path, code: i32, needle: &str) {
    let _ = std::fs::remove_file(out);
    let r = stdgen().arg("clip").args(args).output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(
        r.status.code(),
        Some(code),
        "{args:?}: exit code; stderr:\n{err}"
    );
    assert!(
        err.contains(needle),
        "{args:?}: should name '{needle}':\n{err}"
    );
    assert!(!out.exists(), "{args:?}: an output file was written");
}

#[test]
fn clip_cli_refuses_bad_inputs_by_name() {
    let g = Golden::open("mv_tiny/case.safetensors");
    let png = tmp("refusals.png");
    write_png(&png, &g.f32("cond_image"), 128, 64, -1.0, 2.0);
    let png = png.to_str().unwrap().to_string();
    let out = tmp("refused.safetensors");
    let o = out.to_str().unwrap();
    let model = golden_path("mv_tiny/image_encoder");
    refused(
        &["--model", "/nonexistent/enc", "--image", &png, "--out", o],
        &out,
        2,
        "/nonexistent/enc",
    );
    // A VAE folder is not an image encoder: its config names the wrong model.
    let vae = golden_path("mv_tiny/vae");
    refused(
        &["--model", &vae, "--image", &png, "--out", o],
        &out,
        1,
        "model_type",
    );
    refused(
        &[
            "--model",
            &model,
            "--image",
            "/nonexistent/pic.png",
            "--out",
            o,
        ],
        &out,
        1,
        "/nonexistent/pic.png",
    );
    refused(
        &[
            "--model",
            &model,
            "--image",
            &png,
            "--out",
            o,
            "--preprocess",
            "lanczos",
        ],
        &out,
        2,
        "lanczos",
    );
}

/// `--half`: the embeddings of `ClipVision::load_with(.., F16)` bit for bit, within the f16-weight bound of
/// tests/clip_golden.rs (2e-3 relative L2) of the f32 run yet not equal to it, and the load line reports
/// the f16 weights' device memory.
#[test]
fn clip_cli_half_stores_f16_weights_within_the_bound() {
    use stdgen::nn::diffusion::clip::WeightPrecision;
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let [_, _, h, w]: [usize; 4] = g.shape("cond_image").try_into().unwrap();
        let png = tmp("half.png");
        write_png(&png, &g.f32("cond_image"), h, w, -1.0, 2.0);
        let out = tmp("half-embeds.safetensors");
        let _ = std::fs::remove_file(&out);
        let model = golden_path("mv_tiny/image_encoder");
        let r = stdgen()
            .args(["clip", "--half", "--model", &model, "--image"])
            .arg(&png)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{:?}\n{stderr}", r.status);
        let (_, got) = read_embeds(&out);
        let (px, s) = read_image(&png, 1).unwrap();
        let half = ClipVision::load_with(gpu, Path::new(&model), WeightPrecision::F16).unwrap();
        let lib = half
            .encode_image(&px, s, Preprocess::Multiview, None)
            .unwrap();
        assert_eq!(got, lib.image_embeds, "CLI --half and library F16 differ");
        let want = format!("({} bytes of weights on the device)", half.weight_bytes());
        assert!(stderr.contains(&want), "stderr {stderr:?}, want {want:?}");
        let full = ClipVision::load(gpu, Path::new(&model)).unwrap();
        let f32_embeds = full
            .encode_image(&px, s, Preprocess::Multiview, None)
            .unwrap()
            .image_embeds;
        let r = rel_l2(&got, &f32_embeds);
        eprintln!("--half vs f32 embeds: rel L2 {r:e}");
        assert!(r <= 2e-3 && r > 0.0, "--half vs f32: rel L2 {r:e}");
        let _ = std::fs::remove_file(&out);
    });
}
