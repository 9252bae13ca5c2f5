//! `stdgen text-embed` on the tiny canonicalisation pipeline folder (`golden/canon_tiny`): prints the shape
//! and norm, writes the embeddings the library computes for the same prompts (bit for bit), within the
//! golden bound of `text_embeddings_cfg`; bad folders and arguments are refused by name with nothing
//! written.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use stdgen::nn::diffusion::clip_text::TEXT_EMBEDS_KEY;
use stdgen::nn::diffusion::{ClipText, Tokenizer};
use support::gpu::with_gpu;
use support::{golden_path, Golden};

/// Relative L2 bound to the golden `text_embeddings_cfg`, as tests/clip_text_golden.rs states it.
const TEXT_REL: f64 = 5e-6;

fn stdgen() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stdgen"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stdgen-text-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn read_embeds(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(st.names().len(), 1, "one tensor");
    let t = st.tensor(TEXT_EMBEDS_KEY).unwrap();
    let v = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (t.shape().to_vec(), v)
}

#[test]
fn text_embed_cli_writes_the_library_embeddings() {
    with_gpu(|gpu| {
        let model = golden_path("canon_tiny");
        let out = tmp("cfg.safetensors");
        let _ = std::fs::remove_file(&out);
        let r = stdgen()
            .args(["text-embed", "--model", &model, "--prompt", "", "--prompt"])
            .arg("high quality, best quality")
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&r.stdout);
        assert!(
            r.status.success(),
            "{:?}\n{}",
            r.status,
            String::from_utf8_lossy(&r.stderr)
        );
        let (shape, got) = read_embeds(&out);
        assert_eq!(shape, vec![2, 77, 24]);
        let m = Path::new(&model);
        let tok = Tokenizer::load(&m.join("tokenizer")).unwrap();
        let enc = ClipText::load(gpu, &m.join("text_encoder")).unwrap();
        let lib = enc
            .encode_prompts(&tok, &["", "high quality, best quality"])
            .unwrap();
        assert_eq!(got, lib, "CLI and library differ");
        let norm = got.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt();
        let line = format!("text_embeddings [2, 77, 24] norm {norm:.6}");
        assert!(stdout.contains(&line), "stdout {stdout:?}, want {line:?}");
        let want = Golden::open("canon_tiny/case.safetensors").f32("text_embeddings_cfg");
        let num: f64 = got
            .iter()
            .zip(&want)
            .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
            .sum();
        let den: f64 = want.iter().map(|&b| (b as f64).powi(2)).sum();
        let rel = (num / den).sqrt();
        eprintln!("CLI text_embeddings vs golden: rel L2 {rel:e}");
        assert!(rel <= TEXT_REL, "rel L2 {rel:e}");
        let _ = std::fs::remove_file(&out);
    });
}

fn refused(args: &[&str], out: &Path, code: i32, needle: &str) {
    let _ = std::fs::remove_file(out);
    let r = stdgen().arg("text-embed").args(args).output().unwrap();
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
fn text_embed_cli_refuses_bad_inputs_by_name() {
    let out = tmp("refused.safetensors");
    let o = out.to_str().unwrap();
    refused(
        &["--model", "/nonexistent/pipe", "--prompt", "a", "--out", o],
        &out,
        2,
        "/nonexistent/pipe/tokenizer",
    );
    // mv_tiny has no tokenizer/ folder.
    let mv = golden_path("mv_tiny");
    refused(
        &["--model", &mv, "--prompt", "a", "--out", o],
        &out,
        2,
        "tokenizer",
    );
    // A pipeline folder whose text_encoder is some other model: named by its config.
    let fake = tmp("fake-pipe");
    let _ = std::fs::remove_dir_all(&fake);
    std::fs::create_dir_all(fake.join("text_encoder")).unwrap();
    let canon = PathBuf::from(golden_path("canon_tiny"));
    std::fs::create_dir_all(fake.join("tokenizer")).unwrap();
    for f in [
        "vocab.json",
        "merges.txt",
        "tokenizer_config.json",
        "special_tokens_map.json",
    ] {
        std::fs::copy(
            canon.join("tokenizer").join(f),
            fake.join("tokenizer").join(f),
        )
        .unwrap();
    }
    std::fs::copy(
        canon.join("image_encoder/config.json"),
        fake.join("text_encoder/config.json"),
    )
    .unwrap();
    let f = fake.to_str().unwrap();
    refused(
        &["--model", f, "--prompt", "a", "--out", o],
        &out,
        1,
        "model_type",
    );
    let _ = std::fs::remove_dir_all(&fake);
    // No prompt at all: clap refuses it.
    refused(&["--model", &mv, "--out", o], &out, 2, "--prompt");
}
