//! `stdgen vae` on the tiny VAE (`golden/mv_tiny/vae`): --encode writes the latents the library computes
//! for the same PNG (bit for bit) and close to the golden latents of the unquantised image; --decode
//! writes the PNG of the library's decode; bad folders, image sizes and latents files are refused by name
//! with nothing written.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use stdgen::nn::diffusion::latents::{read_image, read_latents};
use stdgen::nn::diffusion::Vae;
use support::gpu::with_gpu;
use support::{golden_path, rel_err, Golden};

fn stdgen() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stdgen"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stdgen-vae-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn model() -> String {
    golden_path("mv_tiny/vae")
}

/// Writes planar `[3, h, w]` values in [-1, 1] as an 8-bit PNG.
fn write_png(path: &Path, x: &[f32], h: usize, w: usize) {
    let mut rgb = vec![0u8; 3 * h * w];
    for p in 0..h * w {
        for c in 0..3 {
            rgb[3 * p + c] = ((x[c * h * w + p] + 1.0) / 2.0 * 255.0)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    image::RgbImage::from_raw(w as u32, h as u32, rgb)
        .unwrap()
        .save(path)
        .unwrap();
}

fn run_ok(args: &[&str]) {
    let r = stdgen().arg("vae").args(args).output().unwrap();
    assert!(
        r.status.success(),
        "{args:?}: {:?}\n{}",
        r.status,
        String::from_utf8_lossy(&r.stderr)
    );
}

fn refused(args: &[&str], out: &Path, code: i32, needle: &str) {
    let _ = std::fs::remove_file(out);
    let r = stdgen().arg("vae").args(args).output().unwrap();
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
fn vae_cli_encodes_and_decodes_the_tiny_vae() {
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let [_, _, h, w]: [usize; 4] = g.shape("cond_image").try_into().unwrap();
        let png = tmp("cond.png");
        write_png(&png, &g.f32("cond_image"), h, w);
        let lat = tmp("latents.safetensors");
        let _ = std::fs::remove_file(&lat);
        run_ok(&[
            "--model",
            &model(),
            "--encode",
            png.to_str().unwrap(),
            "--out",
            lat.to_str().unwrap(),
        ]);
        let (z, shape) = read_latents(&lat).unwrap();
        assert_eq!(shape, [1, 4, h / 8, w / 8]);
        let vae = Vae::load(gpu, Path::new(&model())).unwrap();
        let (pixels, pshape) = read_image(&png, 8).unwrap();
        let enc = vae.encode(&pixels, pshape, None).unwrap();
        assert_eq!(
            z, enc.latents,
            "the CLI's latents differ from the library's"
        );
        // 8-bit quantisation of the input moves the latents from the golden ones (measured 2.0e-2 relative
        // with the tiny random VAE); those of the image turned upside down are far further away (1.1).
        let e = rel_err("cli latents", &z, &g.f32("vae_latents_scaled"));
        println!("latents of the 8-bit image vs golden: rel {e:.2e}");
        assert!(e < 5e-2, "{e:.3e}");
        let flipped: Vec<f32> = pixels.iter().rev().copied().collect();
        let other = vae.encode(&flipped, pshape, None).unwrap();
        let e_other = rel_err("flipped", &other.latents, &g.f32("vae_latents_scaled"));
        println!("latents of the flipped image vs golden: rel {e_other:.2e}");
        assert!(e_other > 10.0 * e, "{e_other:.3e}");

        let dec = tmp("decoded.png");
        let _ = std::fs::remove_file(&dec);
        run_ok(&[
            "--model",
            &model(),
            "--decode",
            lat.to_str().unwrap(),
            "--out",
            dec.to_str().unwrap(),
        ]);
        let img = image::open(&dec).unwrap().to_rgb8();
        assert_eq!((img.width() as usize, img.height() as usize), (w, h));
        let want = vae.decode(&z, shape, None).unwrap();
        for (p, px) in img.pixels().enumerate() {
            for c in 0..3 {
                let v = ((want[c * h * w + p] / 2.0 + 0.5).clamp(0.0, 1.0) * 255.0).round() as u8;
                assert_eq!(px[c], v, "pixel {p} channel {c}");
            }
        }
    });
}

#[test]
fn vae_cli_refuses_bad_input_by_name() {
    let out = tmp("refused.safetensors");
    let m = model();
    let o = out.to_str().unwrap();
    refused(
        &[
            "--model",
            "/nonexistent/vae",
            "--encode",
            "x.png",
            "--out",
            o,
        ],
        &out,
        2,
        "/nonexistent/vae",
    );
    let odd = tmp("odd.png");
    write_png(&odd, &vec![0.0; 3 * 100 * 60], 100, 60);
    refused(
        &["--model", &m, "--encode", odd.to_str().unwrap(), "--out", o],
        &out,
        2,
        "60x100",
    );
    let wrong = tmp("wrong.safetensors");
    let data = [0f32; 4];
    let view = safetensors::tensor::TensorView::new(
        safetensors::Dtype::F32,
        vec![4],
        bytemuck::cast_slice(&data),
    )
    .unwrap();
    safetensors::serialize_to_file([("z", view)], None, &wrong).unwrap();
    let png_out = tmp("refused.png");
    refused(
        &[
            "--model",
            &m,
            "--decode",
            wrong.to_str().unwrap(),
            "--out",
            png_out.to_str().unwrap(),
        ],
        &png_out,
        2,
        "no tensor 'latents' (found: z)",
    );
    refused(
        &[
            "--model",
            &m,
            "--encode",
            "a.png",
            "--decode",
            "b.safetensors",
            "--out",
            o,
        ],
        &out,
        2,
        "cannot be used with",
    );
}

/// `--half`: the latents and decoded image of `Vae::load_with(.., F16)` exactly, within the f16-weight
/// bound of tests/vae_golden.rs (3e-3 relative L2) of the f32 run yet not equal to it.
#[test]
fn vae_cli_half_stores_f16_weights_within_the_bound() {
    use stdgen::nn::diffusion::vae::WeightPrecision;
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let [_, _, h, w]: [usize; 4] = g.shape("cond_image").try_into().unwrap();
        let png = tmp("half-cond.png");
        write_png(&png, &g.f32("cond_image"), h, w);
        let lat = tmp("half-latents.safetensors");
        let _ = std::fs::remove_file(&lat);
        run_ok(&[
            "--half",
            "--model",
            &model(),
            "--encode",
            png.to_str().unwrap(),
            "--out",
            lat.to_str().unwrap(),
        ]);
        let (z, shape) = read_latents(&lat).unwrap();
        assert_eq!(shape, [1, 4, h / 8, w / 8]);
        let dir = PathBuf::from(model());
        let half = Vae::load_with(gpu, &dir, WeightPrecision::F16).unwrap();
        let full = Vae::load(gpu, &dir).unwrap();
        let (pixels, pshape) = read_image(&png, 8).unwrap();
        assert_eq!(z, half.encode(&pixels, pshape, None).unwrap().latents);
        let e = rel_err(
            "--half latents",
            &z,
            &full.encode(&pixels, pshape, None).unwrap().latents,
        );
        println!("--half vs f32 latents: rel {e:.2e}");
        assert!(e <= 3e-3 && e > 0.0, "{e:.3e}");
        let dec = tmp("half-decoded.png");
        let _ = std::fs::remove_file(&dec);
        run_ok(&[
            "--half",
            "--model",
            &model(),
            "--decode",
            lat.to_str().unwrap(),
            "--out",
            dec.to_str().unwrap(),
        ]);
        let img = image::open(&dec).unwrap().to_rgb8();
        assert_eq!((img.width() as usize, img.height() as usize), (w, h));
        let want = half.decode(&z, shape, None).unwrap();
        for (p, px) in img.pixels().enumerate() {
            for c in 0..3 {
                let v = ((want[c * h * w + p] / 2.0 + 0.5).clamp(0.0, 1.0) * 255.0).round() as u8;
                assert_eq!(px[c], v, "--half decode: pixel {p} channel {c}");
            }
        }
        let _ = std::fs::remove_file(&lat);
        let _ = std::fs::remove_file(&dec);
    });
}
