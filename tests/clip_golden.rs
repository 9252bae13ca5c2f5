//! The CLIP vision tower with projection and its two preprocessing paths against the original code's run
//! (`golden/mv_tiny`, `golden/canon_tiny`: transformers 4.42 `CLIPVisionModelWithProjection`, kornia and
//! torchvision resizes), on the GPU with validation on. Errors are relative L2, `||got - want|| / ||want||`,
//! over the whole tensor, plus NaN/inf checks.

mod support;

use safetensors::tensor::TensorView;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use stdgen::nn::diffusion::clip::WeightPrecision;
use stdgen::nn::diffusion::preprocess::{
    clip_preprocess_canonicalize, clip_preprocess_multiview, resize_bicubic_align_corners,
};
use stdgen::nn::diffusion::ClipVision;
use stdgen::nn::trace::Trace;
use support::golden_path;
use support::gpu::with_gpu;
use support::Golden;

/// Bound on every CLIP intermediate (relative L2): measured worst 1.3e-6 on lavapipe (clip_patch_embeds;
/// image_embeds 3.8e-7 / 4.8e-7), about the ~1e-6 drift the golden README expects across CPU/BLAS types;
/// issue 7 asks for 1e-4. A 1e-2 error in one bias of layer 1 gives ~1e-3 (the test below).
const CLIP_REL: f64 = 5e-6;
/// Bound on the multi-view preprocessing (relative L2): f32 in torch's order; measured 3.5e-7.
const PRE_REL: f64 = 1e-6;
/// Bound on the antialiased (torchvision) resize and the canonicalisation preprocessing, the golden
/// README's own 5e-5 for the AA resize; measured 3.7e-6 (resize_test) and 5.2e-7 (clip_pixel_values).
const AA_REL: f64 = 5e-5;

fn rel_l2(got: &[f32], want: &[f32], what: &str) -> f64 {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(g.is_finite(), "{what}: got[{i}] = {g}");
        assert!(w.is_finite(), "{what}: want[{i}] = {w}");
        num += (g as f64 - w as f64).powi(2);
        den += (w as f64).powi(2);
    }
    (num / den).sqrt()
}

fn encoder_dir(case: &str) -> PathBuf {
    PathBuf::from(golden_path(&format!("{case}/image_encoder")))
}

/// Runs the tower on the case's `clip_pixel_values` and checks every `clip_*` tensor the case holds;
/// returns the worst relative error, per name.
fn check_case(gpu: &stdgen::gpu::Gpu, case: &str, dir: &Path) -> Vec<(String, f64)> {
    check_case_with(gpu, case, dir, WeightPrecision::F32)
}

/// [`check_case`] with the weights loaded in `precision`.
fn check_case_with(
    gpu: &stdgen::gpu::Gpu,
    case: &str,
    dir: &Path,
    precision: WeightPrecision,
) -> Vec<(String, f64)> {
    let g = Golden::open(&format!("{case}/case.safetensors"));
    let clip = ClipVision::load_with(gpu, dir, precision).unwrap();
    let cfg = clip.config().clone();
    let pixels = g.f32("clip_pixel_values");
    let mut tr = Trace::default();
    let out = clip.forward(&pixels, 1, Some(&mut tr)).unwrap();
    let mut names = vec![
        "clip_embeddings",
        "clip_pre_layrnorm",
        "clip_pooled_post_layernorm",
        "clip_image_embeds",
    ];
    let layers: Vec<String> = (0..cfg.num_hidden_layers)
        .map(|i| format!("clip_layer{i}_out"))
        .collect();
    names.extend(layers.iter().map(String::as_str));
    // Only the multi-view case stores these two.
    if case == "mv_tiny" {
        names.extend(["clip_patch_embeds", "clip_last_hidden_state"]);
    }
    let mut res = Vec::new();
    for name in names {
        let want = g.f32(name);
        let got = &tr
            .get(name)
            .unwrap_or_else(|| panic!("{case}: {name} not traced"))
            .data;
        assert_eq!(
            tr.get(name).unwrap().shape,
            g.shape(name),
            "{case} {name}: traced shape"
        );
        res.push((
            name.to_string(),
            rel_l2(got, &want, &format!("{case} {name}")),
        ));
    }
    assert_eq!(
        out.image_embeds,
        tr.get("clip_image_embeds").unwrap().data,
        "{case}: returned embeds differ from the traced ones"
    );
    res
}

#[test]
fn clip_tower_matches_golden_mv_tiny_and_canon_tiny() {
    with_gpu(|gpu| {
        for case in ["mv_tiny", "canon_tiny"] {
            let res = check_case(gpu, case, &encoder_dir(case));
            for (name, r) in &res {
                eprintln!("{case} {name}: rel L2 {r:e}");
                assert!(*r <= CLIP_REL, "{case} {name}: rel L2 {r:e} > {CLIP_REL:e}");
            }
            let want = if case == "mv_tiny" { 8 } else { 6 };
            assert_eq!(res.len(), want, "{case}: tensors checked");
        }
    });
}

/// Bound on every CLIP intermediate with f16 weights (relative L2 against the f32 golden run). f16 rounding
/// is up to 2^-11 (4.9e-4) relative per weight; measured on lavapipe worst 4.5e-4 (mv_tiny
/// clip_layer1_out / clip_last_hidden_state; image_embeds 3.2e-4 mv_tiny, 2.2e-4 canon_tiny). Too loose to
/// see a 1e-2 error in one bias (~1e-3): the f32 test above does that.
const CLIP_F16_REL: f64 = 2e-3;

/// f16 weights (`load_with(.., F16)`): every intermediate within [`CLIP_F16_REL`] of the golden run, the
/// weights in about half the device memory; F32 through `load_with` is `load` exactly.
#[test]
fn clip_tower_with_f16_weights_stays_near_golden() {
    with_gpu(|gpu| {
        for case in ["mv_tiny", "canon_tiny"] {
            let res = check_case_with(gpu, case, &encoder_dir(case), WeightPrecision::F16);
            let worst = res.iter().map(|r| r.1).fold(0.0, f64::max);
            for (name, r) in &res {
                eprintln!("{case} f16 {name}: rel L2 {r:e}");
                assert!(
                    *r <= CLIP_F16_REL,
                    "{case} f16 weights {name}: rel L2 {r:e} > {CLIP_F16_REL:e}"
                );
            }
            // f16 weights must make a difference, or the test would not notice f32 weights being used.
            assert!(worst > 10.0 * CLIP_REL, "{case}: f16 worst {worst:e}");
            let dir = encoder_dir(case);
            let f32w = ClipVision::load(gpu, &dir).unwrap();
            let f16w = ClipVision::load_with(gpu, &dir, WeightPrecision::F16).unwrap();
            let (a, b) = (f32w.weight_bytes(), f16w.weight_bytes());
            eprintln!(
                "{case}: weights {a} bytes f32, {b} bytes f16 ({:.3})",
                b as f64 / a as f64
            );
            assert!(b * 10 < a * 6, "{case}: f16 weights {b} bytes vs f32 {a}");
            let g = Golden::open(&format!("{case}/case.safetensors"));
            let pixels = g.f32("clip_pixel_values");
            let same = ClipVision::load_with(gpu, &dir, WeightPrecision::F32).unwrap();
            assert_eq!(
                same.forward(&pixels, 1, None).unwrap(),
                f32w.forward(&pixels, 1, None).unwrap(),
                "{case}: load_with(F32) differs from load"
            );
        }
    });
}

#[test]
fn clip_preprocess_multiview_matches_kornia() {
    let g = Golden::open("mv_tiny/case.safetensors");
    let img = g.f32("cond_image");
    let s = g.shape("cond_image");
    let got = clip_preprocess_multiview(&img, [s[0], s[1], s[2], s[3]], 224).unwrap();
    let r = rel_l2(
        &got,
        &g.f32("clip_pixel_values"),
        "mv_tiny clip_pixel_values",
    );
    eprintln!("mv_tiny clip_pixel_values: rel L2 {r:e}");
    assert!(r <= PRE_REL, "rel L2 {r:e} > {PRE_REL:e}");
}

#[test]
fn clip_preprocess_canonicalize_matches_torchvision() {
    let g = Golden::open("canon_tiny/case.safetensors");
    // The antialiased downscale of the released 1024x640 input, on a random 320x200 image.
    let r = rel_l2(
        &stdgen::nn::image::resize_bicubic_aa(&g.f32("resize_test_in"), 1, 320, 200, 224, 224)
            .unwrap(),
        &g.f32("resize_test_out"),
        "canon_tiny resize_test_out",
    );
    eprintln!("canon_tiny resize_test_out: rel L2 {r:e}");
    assert!(r <= AA_REL, "rel L2 {r:e} > {AA_REL:e}");
    let img = g.f32("image");
    let s = g.shape("image");
    let got = clip_preprocess_canonicalize(&img, [s[0], s[1], s[2], s[3]], 224).unwrap();
    let r = rel_l2(
        &got,
        &g.f32("clip_pixel_values"),
        "canon_tiny clip_pixel_values",
    );
    eprintln!("canon_tiny clip_pixel_values: rel L2 {r:e}");
    assert!(r <= AA_REL, "rel L2 {r:e} > {AA_REL:e}");
}

#[test]
fn clip_resize_align_corners_keeps_corners_and_constants() {
    // align_corners=True maps corner pixels onto corner pixels exactly, and the weights sum to one.
    let (h, w) = (13, 7);
    let src: Vec<f32> = (0..h * w)
        .map(|i| ((i * 37) % 101) as f32 / 100.0)
        .collect();
    let out = resize_bicubic_align_corners(&src, 1, [h, w], [31, 17]).unwrap();
    assert_eq!(out[0], src[0]);
    assert_eq!(out[16], src[w - 1]);
    assert_eq!(out[30 * 17], src[(h - 1) * w]);
    let c = resize_bicubic_align_corners(&[0.25; 91], 1, [h, w], [31, 17]).unwrap();
    assert!(c.iter().all(|&v| (v - 0.25).abs() < 1e-6), "{c:?}");
    let e = resize_bicubic_align_corners(&src, 1, [h, w], [0, 17]).unwrap_err();
    assert!(e.to_string().contains("zero size"), "{e}");
}

/// Writes a copy of the mv_tiny image encoder whose tensors pass through `edit` (name, shape, data) ->
/// kept entries.
fn edited_encoder(
    name: &str,
    edit: impl Fn(&str, &[usize], Vec<f32>) -> Option<(Vec<usize>, Vec<f32>)>,
) -> PathBuf {
    let src = encoder_dir("mv_tiny");
    let dir = std::env::temp_dir().join(format!("stdgen-clip-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(src.join("config.json"), dir.join("config.json")).unwrap();
    let bytes = std::fs::read(src.join("model.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut kept: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (k, v) in st.tensors() {
        let data: Vec<f32> = v
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        if let Some((shape, d)) = edit(&k, v.shape(), data) {
            kept.push((k, shape, bytemuck::cast_slice(&d).to_vec()));
        }
    }
    let views: Vec<(String, TensorView)> = kept
        .iter()
        .map(|(k, s, b)| {
            (
                k.clone(),
                TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap(),
            )
        })
        .collect();
    let out = safetensors::serialize(views, None::<HashMap<String, String>>).unwrap();
    std::fs::write(dir.join("model.safetensors"), out).unwrap();
    dir
}

#[test]
fn clip_golden_check_fails_when_one_layer_is_wrong() {
    with_gpu(|gpu| {
        // Layer 1's MLP output bias nudged by 1e-2 on one of 32 channels (weights are ~0.02): layer 0 still
        // matches, layer 1 and everything after it must fail the golden bound.
        let dir = edited_encoder("layer1", |k, s, mut d| {
            if k == "vision_model.encoder.layers.1.mlp.fc2.bias" {
                d[3] += 1e-2;
            }
            Some((s.to_vec(), d))
        });
        let res = check_case(gpu, "mv_tiny", &dir);
        let _ = std::fs::remove_dir_all(&dir);
        let get = |n: &str| res.iter().find(|(k, _)| k == n).unwrap().1;
        assert!(get("clip_layer0_out") <= CLIP_REL);
        for n in [
            "clip_layer1_out",
            "clip_pooled_post_layernorm",
            "clip_image_embeds",
        ] {
            assert!(get(n) > CLIP_REL, "{n}: {:e} should fail", get(n));
            eprintln!("one wrong layer: {n} rel L2 {:e}", get(n));
        }
    });
}

#[test]
fn clip_load_names_missing_and_misshaped_tensors() {
    with_gpu(|gpu| {
        let dir = edited_encoder("missing", |k, s, d| {
            (k != "vision_model.encoder.layers.0.self_attn.k_proj.bias").then(|| (s.to_vec(), d))
        });
        let m = ClipVision::load(gpu, &dir).err().unwrap().to_string();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            m.contains("missing vision_model.encoder.layers.0.self_attn.k_proj.bias [32]"),
            "{m}"
        );
        let dir = edited_encoder("shape", |k, s, d| {
            if k == "visual_projection.weight" {
                Some((vec![s[1], s[0]], d))
            } else {
                Some((s.to_vec(), d))
            }
        });
        let m = ClipVision::load(gpu, &dir).err().unwrap().to_string();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            m.contains("mis-shaped visual_projection.weight: found [32, 16], expected [16, 32]"),
            "{m}"
        );
        let m = ClipVision::load(gpu, Path::new("/nonexistent/image_encoder"))
            .err()
            .unwrap()
            .to_string();
        assert!(m.contains("/nonexistent/image_encoder"), "{m}");
    });
}

#[test]
fn clip_config_refuses_unknown_activation_and_bad_heads() {
    let base = std::fs::read_to_string(encoder_dir("mv_tiny").join("config.json")).unwrap();
    let e =
        stdgen::nn::diffusion::ClipConfig::from_json(&base.replace("\"gelu\"", "\"relu\""), "cfg")
            .unwrap_err()
            .to_string();
    assert!(e.contains("hidden_act") && e.contains("relu"), "{e}");
    let e = stdgen::nn::diffusion::ClipConfig::from_json(
        &base.replace("\"num_attention_heads\": 2", "\"num_attention_heads\": 3"),
        "cfg",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("num_attention_heads") && e.contains("3"), "{e}");
    let e = stdgen::nn::diffusion::ClipConfig::from_json(r#"{"hidden_size": 32}"#, "cfg")
        .unwrap_err()
        .to_string();
    assert!(e.contains("model_type"), "{e}");
}

#[test]
fn clip_batch_rows_match_single_images() {
    with_gpu(|gpu| {
        // The multi-view pipeline encodes its 12-row image batch at once (`pipe_clip_image_embeds`): a batch
        // of different images must give each row what that image gives alone (class-token and position
        // copies per image, attention per sequence).
        let clip = ClipVision::load(gpu, &encoder_dir("mv_tiny")).unwrap();
        let a = Golden::open("mv_tiny/case.safetensors").f32("clip_pixel_values");
        let b = Golden::open("canon_tiny/case.safetensors").f32("clip_pixel_values");
        let batch: Vec<f32> = [&a, &b, &a].into_iter().flatten().copied().collect();
        let all = clip.forward(&batch, 3, None).unwrap();
        let p = clip.config().projection_dim;
        for (i, x) in [&a, &b, &a].into_iter().enumerate() {
            let one = clip.forward(x, 1, None).unwrap();
            let r = rel_l2(
                &all.image_embeds[i * p..(i + 1) * p],
                &one.image_embeds,
                &format!("batch row {i}"),
            );
            assert!(r <= 1e-6, "batch row {i}: rel L2 {r:e} to the single image");
        }
        let e = clip.forward(&batch[1..], 3, None).unwrap_err().to_string();
        assert!(e.contains("values for 3 image(s)"), "{e}");
    });
}
