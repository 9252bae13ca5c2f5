//! The diffusion subcommands through the CLI binary on the tiny golden pipelines: `trace --stage
//! multiview|canonicalize` against the golden runs, `multiview` and `canonicalize` writing their images,
//! `generate --picture` end to end into a GLB, and named refusals with nothing written.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use support::{golden_path, rel_err, Golden};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_stdgen"));
    c.env("STDGEN_VALIDATION", "1");
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "stdgen-diffusion-cli-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(c: &mut Command) -> (bool, String) {
    let o = c.output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// A picture of the golden canonicalization input with a transparent border (alpha as the matte).
fn picture(dir: &Path) -> PathBuf {
    let g = Golden::open("canon_tiny/case.safetensors");
    let img = g.f32("image");
    let (h, w) = (128usize, 64usize);
    let (ph, pw) = (150u32, 90u32);
    let mut p = image::RgbaImage::new(pw, ph);
    for y in 0..h {
        for x in 0..w {
            let px = |c: usize| (img[(c * h + y) * w + x] * 255.0).round() as u8;
            p.put_pixel(
                x as u32 + 13,
                y as u32 + 11,
                image::Rgba([px(0), px(1), px(2), 255]),
            );
        }
    }
    let path = dir.join("picture.png");
    p.save(&path).unwrap();
    path
}

fn check(out: &Path, case: &str, names: &[&str], bound: f64) -> usize {
    let bytes = std::fs::read(out).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let g = Golden::open(case);
    for n in names {
        let t = st.tensor(n).unwrap_or_else(|e| panic!("{n}: {e}"));
        assert_eq!(t.shape(), g.shape(n).as_slice(), "{n}: shape");
        let got: Vec<f32> = bytemuck::pod_collect_to_vec(t.data());
        let e = rel_err(n, &got, &g.f32(n));
        println!("{n:36} rel {e:.2e}");
        assert!(e <= bound, "{n}: {e:.3e} > {bound:.0e}");
    }
    st.names().len()
}

#[test]
fn trace_stages_match_the_golden_runs() {
    let d = tmp("trace");
    // The multi-view case cut to level 0 (the trace samples the levels whose noise the case holds).
    let g = Golden::open("mv_tiny/case.safetensors");
    let keep: Vec<String> = g
        .names()
        .into_iter()
        .filter(|n| !n.starts_with("pipe_level1") && !n.starts_with("pipe_level2"))
        .collect();
    let bytes = std::fs::read(golden_path("mv_tiny/case.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = keep
        .iter()
        .map(|n| (n.clone(), st.tensor(n).unwrap()))
        .collect();
    let case = d.join("mv_level0.safetensors");
    std::fs::write(&case, safetensors::serialize(views, None).unwrap()).unwrap();
    let out = d.join("mv_trace.safetensors");
    let (ok, err) = run(bin()
        .args(["trace", "--stage", "multiview", "--model"])
        .arg(golden_path("mv_tiny"))
        .arg("--input")
        .arg(&case)
        .arg("--out")
        .arg(&out));
    assert!(ok, "{err}");
    let n = check(
        &out,
        "mv_tiny/case.safetensors",
        &[
            "clip_image_embeds",
            "pipe_image_latents_cfg",
            "pipe_level0_class_labels",
            "pipe_level0_step0_unet_out",
            "pipe_level0_step2_latents_out",
            "pipe_level0_final_latents",
            "pipe_level0_images",
            "unet_tr_attn_mv_rowwise",
        ],
        1e-4,
    );
    assert!(n > 80, "{n} tensors traced");
    assert!(err.contains("wrote"), "{err}");

    let out = d.join("canon_trace.safetensors");
    let (ok, err) = run(bin()
        .args(["trace", "--stage", "canonicalize", "--model"])
        .arg(golden_path("canon_tiny"))
        .arg("--input")
        .arg(golden_path("canon_tiny/case.safetensors"))
        .arg("--out")
        .arg(&out));
    assert!(ok, "{err}");
    // The text context comes from the folder's own text encoder and tokenizer here.
    check(
        &out,
        "canon_tiny/case.safetensors",
        &[
            "text_embeddings_cfg",
            "image_embeddings_cfg",
            "step0_ref_dict_15",
            "step0_unet_out",
            "final_latents",
            "output_video",
        ],
        1e-4,
    );

    // Refusals: an unknown stage, a case without the inputs; nothing written.
    let bad = d.join("bad.safetensors");
    let (ok, err) = run(bin()
        .args(["trace", "--stage", "unet", "--model"])
        .arg(golden_path("mv_tiny"))
        .arg("--input")
        .arg(&case)
        .arg("--out")
        .arg(&bad));
    assert!(!ok && err.contains("unknown --stage 'unet'"), "{err}");
    let (ok, err) = run(bin()
        .args(["trace", "--stage", "multiview", "--model"])
        .arg(golden_path("mv_tiny"))
        .arg("--input")
        .arg(golden_path("canon_tiny/case.safetensors"))
        .arg("--out")
        .arg(&bad));
    assert!(!ok && err.contains("pipe_timesteps"), "{err}");
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn multiview_canonicalize_and_generate_from_a_picture() {
    let d = tmp("picture");
    let mv = support::diffusion::multiview_model(&d);
    let pic = picture(&d);
    // canonicalize: the A-pose PNG at the requested size.
    let apose = d.join("apose.png");
    let (ok, err) = run(bin()
        .args(["canonicalize", "--model"])
        .arg(golden_path("canon_tiny"))
        .arg("--image")
        .arg(&pic)
        .args(["--size", "128x64", "--steps", "2", "--out"])
        .arg(&apose));
    assert!(ok, "{err}");
    assert!(err.contains("step 2/2"), "{err}");
    let a = image::open(&apose).unwrap();
    assert_eq!((a.width(), a.height()), (64, 128));
    // multiview on it: level0/{normal,color}_{0..5}.png.
    let views = d.join("views");
    let (ok, err) = run(bin()
        .args(["multiview", "--model"])
        .arg(&mv)
        .arg("--image")
        .arg(&apose)
        .args(["--size", "128x64", "--steps", "2", "--levels", "0", "--out"])
        .arg(&views));
    assert!(ok, "{err}");
    for j in 0..6 {
        for k in ["normal", "color"] {
            let p = views.join(format!("level0/{k}_{j}.png"));
            let i = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!((i.width(), i.height()), (64, 128));
        }
    }
    // Refusals, nothing written: no prompt embeddings, a size that is not a multiple of 64, 0 steps.
    let no_prompt = d.join("mv_no_prompt");
    support::diffusion::copy_tree(Path::new(&golden_path("mv_tiny")), &no_prompt, &|_| true);
    let out = d.join("refused");
    let (ok, err) = run(bin()
        .args(["multiview", "--model"])
        .arg(&no_prompt)
        .arg("--image")
        .arg(&apose)
        .args(["--size", "128x64", "--steps", "1", "--levels", "0", "--out"])
        .arg(&out));
    assert!(!ok && err.contains("prompt_embeds.safetensors"), "{err}");
    let (ok, err) = run(bin()
        .args(["multiview", "--model"])
        .arg(&mv)
        .arg("--image")
        .arg(&apose)
        .args(["--size", "100x64", "--out"])
        .arg(&out));
    assert!(
        !ok && err.contains("100x64") && err.contains("multiple of 64"),
        "{err}"
    );
    let (ok, err) = run(bin()
        .args(["canonicalize", "--model"])
        .arg(golden_path("canon_tiny"))
        .arg("--image")
        .arg(&pic)
        .args(["--size", "128x64", "--steps", "0", "--out"])
        .arg(out.join("a.png")));
    assert!(!ok && err.contains("steps is 0"), "{err}");
    let (ok, err) = run(bin()
        .args(["multiview", "--model"])
        .arg(d.join("nowhere"))
        .arg("--image")
        .arg(&apose)
        .arg("--out")
        .arg(&out));
    assert!(!ok && err.contains("does not exist"), "{err}");
    assert!(!out.exists(), "a refused run wrote {}", out.display());

    // generate --picture: canonicalize, multi-view, then the tiny S-LRM, into a GLB; --stages-out keeps
    // the A-pose image and the views.
    let slrm = d.join("tiny.safetensors");
    support::diffusion::tiny_slrm(&slrm);
    let glb = d.join("character.glb");
    let stages = d.join("stages");
    let (ok, err) = run(bin()
        .args(["generate", "--grid", "16x16x24", "--no-textures", "--model"])
        .arg(&slrm)
        .arg("--picture")
        .arg(&pic)
        .arg("--canonicalize-model")
        .arg(golden_path("canon_tiny"))
        .arg("--multiview-model")
        .arg(&mv)
        .args([
            "--canonicalize-size",
            "128x64",
            "--multiview-size",
            "128x64",
            "--steps",
            "2",
            "--seed",
            "7",
            "--stages-out",
        ])
        .arg(&stages)
        .arg("--out")
        .arg(&glb));
    assert!(ok, "{err}");
    assert!(
        err.contains("canonicalize: step 2/2") && err.contains("multiview: step 2/2"),
        "{err}"
    );
    assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
    assert!(stages.join("apose.png").is_file());
    assert!(stages.join("level0/color_5.png").is_file());
    // --picture without the diffusion models: named, nothing written.
    let glb2 = d.join("refused.glb");
    let (ok, err) = run(bin()
        .args(["generate", "--grid", "16x16x24", "--no-textures", "--model"])
        .arg(&slrm)
        .arg("--picture")
        .arg(&pic)
        .arg("--multiview-model")
        .arg(&mv)
        .arg("--out")
        .arg(&glb2));
    assert!(!ok && err.contains("--canonicalize-model"), "{err}");
    assert!(!glb2.exists());
    let _ = std::fs::remove_dir_all(&d);
}
