//! The diffusers `AutoencoderKL` on the GPU against the original code's run (`golden/mv_tiny`,
//! `golden/canon_tiny`), and its CPU reference graph against both: every encoder and decoder intermediate the golden case records, the moments,
//! mean / logvar and scaled latents, and the decoded image; a weight perturbed by 1% in one layer is
//! detected; bad folders and weights give named errors.
//!
//! Error measure: relative L2 error `||got - want|| / ||want||` per tensor (f64) and the largest absolute
//! difference. The golden data were computed by torch in f32 on a CPU; the GPU sums in f32 in another
//! order, so ~1e-7..1e-6 relative is the floor.

mod support;

use std::path::{Path, PathBuf};
use stdgen::gpu::Gpu;
use stdgen::nn::diffusion::vae::{Vae, WeightPrecision, WEIGHTS_FILE};
use stdgen::nn::diffusion::vae_reference::CpuVae;
use stdgen::nn::Trace;
use support::gpu::with_gpu;
use support::{golden_path, rel_err, Golden};

/// Relative L2 bound per intermediate. Measured on lavapipe (`--nocapture`): worst 2.0e-6 (encoder,
/// `vae_enc_conv_out`), 9.1e-7 (decoder, `vae_decoded`), 1.7e-6 (canon_tiny moments); bound 1e-5, an order of magnitude under the 1e-4 issue 7 asks for, and far under
/// what one wrong layer gives (the 1% perturbation test measures 2.0e-3).
const REL_TOL: f64 = 1e-5;
/// Largest absolute difference over the tensor's largest magnitude. Measured: worst 2.5e-6
/// (`vae_latent_logvar`); bound 1e-5.
const MAX_ABS_TOL: f32 = 1e-5;

fn vae_dir(case: &str) -> PathBuf {
    PathBuf::from(golden_path(&format!("{case}/vae")))
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Compares every `names` tensor of `trace` with the golden one (shape and values); returns the worst.
fn check(trace: &Trace, g: &Golden, names: &[String]) -> f64 {
    check_within(trace, g, names, REL_TOL, MAX_ABS_TOL)
}

/// [`check`] with explicit bounds (relative L2, max abs over peak).
fn check_within(trace: &Trace, g: &Golden, names: &[String], rel_tol: f64, abs_tol: f32) -> f64 {
    let mut worst = 0.0f64;
    for name in names {
        let got = trace
            .get(name)
            .unwrap_or_else(|| panic!("{name}: not traced"));
        assert_eq!(got.shape, g.shape(name), "{name}: shape");
        let want = g.f32(name);
        let e = rel_err(name, &got.data, &want);
        let peak = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let abs = max_abs(&got.data, &want);
        println!(
            "{name:28} rel {e:.2e}  max abs {abs:.2e} (peak {peak:.2e}, ratio {:.2e})",
            abs / peak
        );
        assert!(
            e <= rel_tol,
            "{name}: relative error {e:.3e} > {rel_tol:.0e}"
        );
        assert!(
            abs <= abs_tol * peak,
            "{name}: max abs difference {abs:.3e} > {abs_tol:.0e} x peak {peak:.3e}"
        );
        worst = worst.max(e);
    }
    worst
}

fn encoder_names() -> Vec<String> {
    let mut n = vec!["vae_enc_conv_in".to_string()];
    n.extend((0..4).map(|i| format!("vae_enc_down{i}")));
    for s in [
        "vae_enc_mid",
        "vae_enc_conv_out",
        "vae_moments",
        "vae_latent_mean",
        "vae_latent_logvar",
        "vae_latents_scaled",
    ] {
        n.push(s.to_string());
    }
    n
}

fn decoder_names() -> Vec<String> {
    let mut n: Vec<String> = ["vae_dec_post_quant_conv", "vae_dec_conv_in", "vae_dec_mid"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    n.extend((0..4).map(|i| format!("vae_dec_up{i}")));
    n.push("vae_dec_conv_out".into());
    n.push("vae_decoded".into());
    n
}

fn shape4(g: &Golden, name: &str) -> [usize; 4] {
    g.shape(name).try_into().unwrap()
}

/// mv_tiny encodes the condition image (`cond_image`, [-1, 1]): the pipeline's image latents are its
/// `mode() * 0.18215` (README "Batch layout").
#[test]
fn vae_encoder_matches_mv_tiny_intermediates() {
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let vae = Vae::load(gpu, &vae_dir("mv_tiny")).unwrap();
        let mut trace = Trace::default();
        let enc = vae
            .encode(
                &g.f32("cond_image"),
                shape4(&g, "cond_image"),
                Some(&mut trace),
            )
            .unwrap();
        let worst = check(&trace, &g, &encoder_names());
        println!("encoder worst {worst:.2e}");
        // The GPU graph against the CPU reference graph, op for op the same.
        let cpu = CpuVae::load(&vae_dir("mv_tiny"))
            .unwrap()
            .encode(&g.f32("cond_image"), shape4(&g, "cond_image"), None)
            .unwrap();
        let e = rel_err("GPU vs CPU moments", &enc.moments, &cpu.moments);
        println!("GPU vs CPU reference moments: rel {e:.2e}");
        assert!(e <= REL_TOL, "GPU vs CPU moments {e:.3e}");
        assert_eq!(enc.latents, trace.get("vae_latents_scaled").unwrap().data);
        // The same latents are what the pipeline feeds the UNet as image latents (row 6: colour, cond).
        let cfg = g.f32("pipe_image_latents_cfg");
        let per = enc.latents.len();
        let e = rel_err("image latents row 6", &enc.latents, &cfg[6 * per..7 * per]);
        assert!(e <= REL_TOL, "image latents: {e:.3e}");
    });
}

#[test]
fn vae_encoder_matches_canon_tiny_moments() {
    with_gpu(|gpu| {
        let g = Golden::open("canon_tiny/case.safetensors");
        let vae = Vae::load(gpu, &vae_dir("canon_tiny")).unwrap();
        let mut trace = Trace::default();
        vae.encode(
            &g.f32("vae_enc_input"),
            shape4(&g, "vae_enc_input"),
            Some(&mut trace),
        )
        .unwrap();
        check(&trace, &g, &["vae_moments".to_string()]);
    });
}

#[test]
fn vae_decoder_matches_mv_tiny_intermediates() {
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let vae = Vae::load(gpu, &vae_dir("mv_tiny")).unwrap();
        let mut trace = Trace::default();
        let out = vae
            .decode(
                &g.f32("vae_latents_scaled"),
                shape4(&g, "vae_latents_scaled"),
                Some(&mut trace),
            )
            .unwrap();
        let worst = check(&trace, &g, &decoder_names());
        println!("decoder worst {worst:.2e}");
        let cpu = CpuVae::load(&vae_dir("mv_tiny"))
            .unwrap()
            .decode(
                &g.f32("vae_latents_scaled"),
                shape4(&g, "vae_latents_scaled"),
                None,
            )
            .unwrap();
        let e = rel_err("GPU vs CPU decoded", &out, &cpu);
        println!("GPU vs CPU reference decoded: rel {e:.2e}");
        assert!(e <= REL_TOL, "GPU vs CPU decoded {e:.3e}");
        assert_eq!(out, trace.get("vae_decoded").unwrap().data);
    });
}

/// The CPU reference graph (the kernels' CPU references, f64 sums) against the golden run, every
/// intermediate of encoder and decoder; no device needed.
#[test]
fn vae_cpu_reference_matches_mv_tiny_intermediates() {
    let g = Golden::open("mv_tiny/case.safetensors");
    let vae = CpuVae::load(&vae_dir("mv_tiny")).unwrap();
    let mut trace = Trace::default();
    vae.encode(
        &g.f32("cond_image"),
        shape4(&g, "cond_image"),
        Some(&mut trace),
    )
    .unwrap();
    vae.decode(
        &g.f32("vae_latents_scaled"),
        shape4(&g, "vae_latents_scaled"),
        Some(&mut trace),
    )
    .unwrap();
    let mut names = encoder_names();
    names.extend(decoder_names());
    let worst = check(&trace, &g, &names);
    println!("CPU reference worst {worst:.2e}");
    let e = CpuVae::load(&vae_dir("mv_tiny"))
        .unwrap()
        .encode(&[0.0; 3 * 12 * 8], [1, 3, 12, 8], None)
        .unwrap_err();
    assert!(e.message().contains("multiples of 8"), "{}", e.message());
}

/// Writes a copy of the mv_tiny VAE folder with `edit` applied to its tensors.
fn edited_copy(tag: &str, edit: impl Fn(&mut Vec<(String, Vec<usize>, Vec<f32>)>)) -> PathBuf {
    let src = vae_dir("mv_tiny");
    let dir = std::env::temp_dir().join(format!("stdgen-vae-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(src.join("config.json"), dir.join("config.json")).unwrap();
    let g = Golden::open(&format!("mv_tiny/vae/{WEIGHTS_FILE}"));
    let bytes = std::fs::read(src.join(WEIGHTS_FILE)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Vec<usize>, Vec<f32>)> = st
        .names()
        .into_iter()
        .map(|n| (n.to_string(), g.shape(n), g.f32(n)))
        .collect();
    edit(&mut tensors);
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    s.clone(),
                    bytemuck::cast_slice(d),
                )
                .unwrap(),
            )
        })
        .collect();
    safetensors::serialize_to_file(views, None, &dir.join(WEIGHTS_FILE)).unwrap();
    dir
}

/// Relative L2 bound with f16 conv weights against the f32 golden run. f16 rounding is up to 2^-11 (4.9e-4)
/// relative per weight; measured on lavapipe worst 1.28e-3 (`vae_enc_conv_out`), decoder 7.2e-4
/// (`vae_decoded`). Too loose to see one layer 1% off (2.0e-3): the f32 tests do that.
const F16_REL_TOL: f64 = 3e-3;
/// Max abs over peak with f16 conv weights; measured worst 1.53e-3 (`vae_enc_conv_out`).
const F16_MAX_ABS_TOL: f32 = 3e-3;

/// f16 conv weights (`load_with(.., F16)`): every encoder and decoder intermediate of mv_tiny within the
/// f16 bounds of the golden run, measurably off the f32 result (so f16 weights really are read), the
/// weights in about half the device memory; F32 through `load_with` is `load` exactly.
#[test]
fn vae_with_f16_weights_stays_near_golden() {
    with_gpu(|gpu| {
        let g = Golden::open("mv_tiny/case.safetensors");
        let dir = vae_dir("mv_tiny");
        let vae = Vae::load_with(gpu, &dir, WeightPrecision::F16).unwrap();
        let f32w = Vae::load(gpu, &dir).unwrap();
        let (a, b) = (f32w.weight_bytes(), vae.weight_bytes());
        println!(
            "weights: {a} bytes f32, {b} bytes f16 ({:.3})",
            b as f64 / a as f64
        );
        assert!(b * 10 < a * 6, "f16 weights {b} bytes vs f32 {a}");
        let img = g.f32("cond_image");
        let mut trace = Trace::default();
        vae.encode(&img, shape4(&g, "cond_image"), Some(&mut trace))
            .unwrap();
        let enc = check_within(&trace, &g, &encoder_names(), F16_REL_TOL, F16_MAX_ABS_TOL);
        let z = g.f32("vae_latents_scaled");
        let mut trace = Trace::default();
        let out = vae
            .decode(&z, shape4(&g, "vae_latents_scaled"), Some(&mut trace))
            .unwrap();
        let dec = check_within(&trace, &g, &decoder_names(), F16_REL_TOL, F16_MAX_ABS_TOL);
        println!("f16 weights: encoder worst {enc:.2e}, decoder worst {dec:.2e}");
        assert!(enc.max(dec) > 10.0 * REL_TOL, "f16 weights changed nothing");
        let same = Vae::load_with(gpu, &dir, WeightPrecision::F32).unwrap();
        let shape = shape4(&g, "vae_latents_scaled");
        assert_eq!(
            same.decode(&z, shape, None).unwrap(),
            f32w.decode(&z, shape, None).unwrap(),
            "load_with(F32) differs from load"
        );
        assert_ne!(out, f32w.decode(&z, shape, None).unwrap());
    });
}

/// One layer 1% off (the last up block's last conv) moves the decoded image far past the bound.
#[test]
fn vae_golden_comparison_detects_one_wrong_layer() {
    with_gpu(|gpu| {
        let key = "decoder.up_blocks.3.resnets.1.conv2.weight";
        let dir = edited_copy("perturbed", |t| {
            let e = t.iter_mut().find(|e| e.0 == key).unwrap();
            e.2.iter_mut().for_each(|v| *v *= 1.01);
        });
        let g = Golden::open("mv_tiny/case.safetensors");
        let vae = Vae::load(gpu, &dir).unwrap();
        let out = vae
            .decode(
                &g.f32("vae_latents_scaled"),
                shape4(&g, "vae_latents_scaled"),
                None,
            )
            .unwrap();
        let e = rel_err("perturbed vae_decoded", &out, &g.f32("vae_decoded"));
        println!("1% on {key}: vae_decoded rel {e:.2e}");
        assert!(e > 100.0 * REL_TOL, "{e:.3e}");
        std::fs::remove_dir_all(&dir).unwrap();
    });
}

fn load_err(gpu: &Gpu, dir: &Path) -> String {
    match Vae::load(gpu, dir) {
        Ok(_) => panic!("{} loaded", dir.display()),
        Err(e) => format!("{}: {}", e.kind(), e.message()),
    }
}

#[test]
fn vae_load_names_missing_folders_keys_and_shapes() {
    with_gpu(|gpu| {
        let e = load_err(gpu, Path::new("/nonexistent/vae"));
        assert!(
            e.contains("/nonexistent/vae") && e.contains("does not exist"),
            "{e}"
        );
        let missing = edited_copy("missing", |t| {
            t.retain(|e| e.0 != "decoder.mid_block.attentions.0.to_k.bias")
        });
        let e = load_err(gpu, &missing);
        assert!(
            e.starts_with("weight mismatch")
                && e.contains("missing decoder.mid_block.attentions.0.to_k.bias [16]"),
            "{e}"
        );
        let shaped = edited_copy("shaped", |t| {
            let e = t.iter_mut().find(|e| e.0 == "quant_conv.weight").unwrap();
            e.1 = vec![8, 4, 1, 2];
        });
        let e = load_err(gpu, &shaped);
        assert!(
            e.contains("mis-shaped quant_conv.weight: found [8, 4, 1, 2], expected [8, 8, 1, 1]"),
            "{e}"
        );
        let extra = edited_copy("extra", |t| {
            t.push(("encoder.extra".into(), vec![2], vec![0.0; 2]))
        });
        let e = load_err(gpu, &extra);
        assert!(e.contains("unexpected encoder.extra [2]"), "{e}");
        let nofile = edited_copy("nofile", |_| {});
        std::fs::remove_file(nofile.join(WEIGHTS_FILE)).unwrap();
        let e = load_err(gpu, &nofile);
        assert!(e.contains(WEIGHTS_FILE), "{e}");
        let badcfg = edited_copy("badcfg", |_| {});
        let text = std::fs::read_to_string(badcfg.join("config.json"))
            .unwrap()
            .replace("\"UpDecoderBlock2D\"", "\"AttnUpDecoderBlock2D\"");
        std::fs::write(badcfg.join("config.json"), text).unwrap();
        let e = load_err(gpu, &badcfg);
        assert!(
            e.contains("up_block_types") && e.contains("AttnUpDecoderBlock2D"),
            "{e}"
        );
        // Wrong input sizes are named.
        let vae = Vae::load(gpu, &vae_dir("mv_tiny")).unwrap();
        let e = vae
            .encode(&[0.0; 3 * 12 * 8], [1, 3, 12, 8], None)
            .unwrap_err();
        assert!(
            e.message().contains("[1, 3, 12, 8]") && e.message().contains("multiples of 8"),
            "{}",
            e.message()
        );
        let e = vae.decode(&[0.0; 3 * 4], [1, 3, 2, 2], None).unwrap_err();
        assert!(e.message().contains("[1, 3, 2, 2]"), "{}", e.message());
        for d in [missing, shaped, extra, nofile, badcfg] {
            std::fs::remove_dir_all(d).unwrap();
        }
    });
}
