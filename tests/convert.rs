//! The converter against the golden tiny checkpoints, and damaged checkpoints built on the fly.

use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use stdgen::nn::config::ModelConfig;
use stdgen::nn::convert::{convert, ConvertOptions};
use stdgen::nn::pth::PthCheckpoint;
use stdgen::nn::weights::Weights;
use stdgen::Error;

const TINY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/golden/slrm_tiny");

fn tiny(file: &str) -> PathBuf {
    Path::new(TINY).join(file)
}

fn tiny_config() -> ModelConfig {
    ModelConfig::from_config_file(&tiny("config.json")).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stdgen-convert-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn opts(config: Option<ModelConfig>, half: bool, merge_lora: bool) -> ConvertOptions {
    ConvertOptions {
        config,
        half,
        merge_lora,
    }
}

fn golden_bytes() -> Vec<u8> {
    std::fs::read(tiny("weights.safetensors")).unwrap()
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn f16s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(2)
        .map(|c| half::f16::from_le_bytes(c.try_into().unwrap()).to_f32())
        .collect()
}

fn assert_dir_has_only(dir: &Path, names: &[&str]) {
    let mut found: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    assert_eq!(found, names, "leftover files in {}", dir.display());
}

#[test]
fn tiny_pth_converts_bit_identical_and_config_round_trips() {
    let dir = scratch("identical");
    let out = dir.join("tiny.safetensors");
    let cfg = tiny_config();
    let report = convert(
        &tiny("weights.pth"),
        &out,
        &opts(Some(cfg.clone()), false, false),
    )
    .unwrap();
    assert_eq!(report.tensors, 147);
    let gold = golden_bytes();
    let gold = SafeTensors::deserialize(&gold).unwrap();
    let got = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&got).unwrap();
    let mut gn = gold.names();
    let mut on = got.names();
    gn.sort();
    on.sort();
    assert_eq!(gn, on);
    for name in gn {
        let (g, o) = (gold.tensor(name).unwrap(), got.tensor(name).unwrap());
        assert_eq!(o.dtype(), Dtype::F32, "{name}");
        assert_eq!(g.shape(), o.shape(), "{name}");
        assert_eq!(g.data(), o.data(), "{name} differs");
    }
    let w = Weights::open(&out).unwrap();
    assert_eq!(w.config(), &cfg);
    assert!(!w.lora_merged());
    w.check_layout(&cfg).unwrap();
    assert_dir_has_only(&dir, &["tiny.safetensors"]);
}

#[test]
fn tiny_layout_equals_golden_safetensors() {
    let cfg = tiny_config();
    let w = Weights::open_with_config(&tiny("weights.safetensors"), cfg.clone()).unwrap();
    let mut want = cfg.expected_layout();
    want.sort();
    let have: Vec<(String, Vec<usize>)> = w.layout().into_iter().collect();
    assert_eq!(have, want);
    w.check_layout(&cfg).unwrap();
}

#[test]
fn plain_safetensors_without_config_is_refused() {
    let err = Weights::open(&tiny("weights.safetensors")).err().unwrap();
    assert!(
        matches!(err, Error::Format(_)) && err.message().contains("stdgen_config"),
        "{err}"
    );
}

#[test]
fn fp16_shared_storage_views_equal_rounded_weights() {
    let ck = PthCheckpoint::open(&tiny("weights_fp16_views.pth")).unwrap();
    let storages: std::collections::HashSet<_> =
        ck.tensors().iter().map(|t| t.storage.clone()).collect();
    assert_eq!(storages.len(), 1, "the fixture shares one storage");
    let dir = scratch("fp16views");
    let out = dir.join("v.safetensors");
    convert(
        &tiny("weights_fp16_views.pth"),
        &out,
        &opts(Some(tiny_config()), false, false),
    )
    .unwrap();
    let gold = golden_bytes();
    let gold = SafeTensors::deserialize(&gold).unwrap();
    let got = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&got).unwrap();
    assert_eq!(got.len(), gold.len());
    for (name, g) in gold.tensors() {
        let want: Vec<f32> = f32s(g.data())
            .iter()
            .map(|&x| half::f16::from_f32(x).to_f32())
            .collect();
        let o = got.tensor(&name).unwrap();
        assert_eq!(o.shape(), g.shape(), "{name}");
        assert_eq!(f32s(o.data()), want, "{name}");
    }
}

#[test]
fn half_output_is_f16_of_the_weights() {
    let dir = scratch("half");
    let out = dir.join("h.safetensors");
    let r = convert(
        &tiny("weights.pth"),
        &out,
        &opts(Some(tiny_config()), true, false),
    )
    .unwrap();
    assert!(r.half);
    let gold = golden_bytes();
    let gold = SafeTensors::deserialize(&gold).unwrap();
    let got = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&got).unwrap();
    for (name, g) in gold.tensors() {
        let o = got.tensor(&name).unwrap();
        assert_eq!(o.dtype(), Dtype::F16, "{name}");
        let want: Vec<f32> = f32s(g.data())
            .iter()
            .map(|&x| half::f16::from_f32(x).to_f32())
            .collect();
        assert_eq!(f16s(o.data()), want, "{name}");
    }
    let w = Weights::open(&out).unwrap();
    let v = w.f32("transformer.norm.weight").unwrap();
    assert_eq!(
        &*v,
        &f16s(got.tensor("transformer.norm.weight").unwrap().data())[..]
    );
}

/// `W + s * B @ A` computed directly from the golden safetensors.
fn reference_merge(gold: &SafeTensors, base: &str, a: &str, b: &str, s: f64) -> Vec<f32> {
    let (w, wa, wb) = (
        gold.tensor(base).unwrap(),
        gold.tensor(a).unwrap(),
        gold.tensor(b).unwrap(),
    );
    let (out, inp, r) = (w.shape()[0], w.shape()[1], wa.shape()[0]);
    let (w, a, b) = (f32s(w.data()), f32s(wa.data()), f32s(wb.data()));
    let mut m = vec![0f32; out * inp];
    for o in 0..out {
        for i in 0..inp {
            let d: f64 = (0..r)
                .map(|k| b[o * r + k] as f64 * a[k * inp + i] as f64)
                .sum();
            m[o * inp + i] = (w[o * inp + i] as f64 + s * d) as f32;
        }
    }
    m
}

#[test]
fn merge_lora_output_equals_w_plus_ba_over_r() {
    let dir = scratch("merge");
    let out = dir.join("m.safetensors");
    let cfg = tiny_config();
    let r = convert(
        &tiny("weights.pth"),
        &out,
        &opts(Some(cfg.clone()), false, true),
    )
    .unwrap();
    assert_eq!(r.tensors, 147 - 2 * 6 * cfg.transformer_layers);
    let gold = golden_bytes();
    let gold = SafeTensors::deserialize(&gold).unwrap();
    let got = std::fs::read(&out).unwrap();
    let got = SafeTensors::deserialize(&got).unwrap();
    assert!(got.names().iter().all(|n| !n.contains("_lora_")));
    let unmerged = Weights::open_with_config(&tiny("weights.safetensors"), cfg.clone()).unwrap();
    let targets = cfg.lora_targets();
    assert_eq!(targets.len(), 12);
    for t in &targets {
        let want = reference_merge(&gold, &t.base, &t.a, &t.b, 1.0 / cfg.lora_rank as f64);
        let plain = f32s(gold.tensor(&t.base).unwrap().data());
        assert_ne!(want, plain, "{}: LoRA update is not zero", t.base);
        for (label, have) in [
            ("converted", f32s(got.tensor(&t.base).unwrap().data())),
            ("Weights::merged", unmerged.merged(&t.base).unwrap()),
        ] {
            assert_eq!(have.len(), want.len(), "{label} {}: length", t.base);
            for (i, (h, e)) in have.iter().zip(&want).enumerate() {
                assert!(
                    (h - e).abs() <= 1e-6 * e.abs().max(1e-3),
                    "{label} {}[{i}]: {h} vs {e}",
                    t.base
                );
            }
        }
    }
    // Untouched tensors stay bit-identical.
    assert_eq!(
        got.tensor("transformer.norm.weight").unwrap().data(),
        gold.tensor("transformer.norm.weight").unwrap().data()
    );
    let w = Weights::open(&out).unwrap();
    assert!(w.lora_merged());
    w.check_layout(&cfg).unwrap();
    assert_eq!(
        w.merged(&targets[0].base).unwrap(),
        f32s(got.tensor(&targets[0].base).unwrap().data())
    );
}

fn expect_err(input: &Path, cfg: Option<ModelConfig>, dir: &Path) -> Error {
    let out = dir.join("out.safetensors");
    let err = convert(input, &out, &opts(cfg, false, false)).expect_err("conversion must fail");
    assert!(!out.exists(), "a failed conversion left {}", out.display());
    err
}

#[test]
fn truncated_zip_is_named() {
    let dir = scratch("trunc");
    let bytes = std::fs::read(tiny("weights.pth")).unwrap();
    let p = dir.join("t.pth");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let err = expect_err(&p, Some(tiny_config()), &dir);
    assert!(
        matches!(err, Error::Format(_)) && err.message().contains("truncated"),
        "{err}"
    );
    assert_dir_has_only(&dir, &["t.pth"]);
}

#[test]
fn wrong_magic_is_named() {
    let dir = scratch("magic");
    let p = dir.join("r.pth");
    let mut x = 0x1234_5678u32;
    let junk: Vec<u8> = (0..4096)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x as u8
        })
        .collect();
    std::fs::write(&p, &junk).unwrap();
    let err = expect_err(&p, Some(tiny_config()), &dir);
    assert!(
        matches!(err, Error::Format(_)) && err.message().contains("wrong magic"),
        "{err}"
    );
}

/// Rewrites `weights.pth` with record `data/<key>` cut short by 4 bytes.
fn shorten_record(key: &str, out: &Path) {
    let mut src = zip::ZipArchive::new(std::fs::File::open(tiny("weights.pth")).unwrap()).unwrap();
    let mut dst = zip::ZipWriter::new(std::fs::File::create(out).unwrap());
    let o =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for i in 0..src.len() {
        let mut f = src.by_index(i).unwrap();
        let name = f.name().to_string();
        let mut data = Vec::new();
        f.read_to_end(&mut data).unwrap();
        if name.ends_with(&format!("/data/{key}")) {
            data.truncate(data.len() - 4);
        }
        dst.start_file(name, o).unwrap();
        dst.write_all(&data).unwrap();
    }
    dst.finish().unwrap();
}

#[test]
fn short_storage_names_tensor_and_sizes() {
    let dir = scratch("short");
    let ck = PthCheckpoint::open(&tiny("weights.pth")).unwrap();
    let victim = ck.tensors()[5].clone();
    let p = dir.join("s.pth");
    shorten_record(&victim.storage, &p);
    let err = expect_err(&p, Some(tiny_config()), &dir);
    let need = victim.numel() * 4;
    let m = err.message();
    assert!(matches!(err, Error::Format(_)), "{err}");
    assert!(
        m.contains(&victim.name)
            && m.contains(&format!("need {need} bytes"))
            && m.contains(&format!("has {}", need - 4)),
        "{err}"
    );
}

#[test]
fn missing_unexpected_and_misshaped_tensors_are_named() {
    let dir = scratch("layout");
    let pth = tiny("weights.pth");
    let mut more = tiny_config();
    more.vit_layers = 3;
    let err = expect_err(&pth, Some(more), &dir);
    assert!(matches!(err, Error::WeightMismatch(_)), "{err}");
    assert!(
        err.message()
            .contains("missing encoder.model.encoder.layer.2.output.dense.weight [48, 96]"),
        "{err}"
    );

    let mut fewer = tiny_config();
    fewer.transformer_layers = 1;
    let err = expect_err(&pth, Some(fewer), &dir);
    assert!(matches!(err, Error::WeightMismatch(_)), "{err}");
    assert!(
        err.message()
            .contains("unexpected transformer.layers.1.self_attn.qkv_lora_B [192, 4]"),
        "{err}"
    );

    let mut wide = tiny_config();
    wide.vit_intermediate = 100;
    let err = expect_err(&pth, Some(wide), &dir);
    assert!(matches!(err, Error::WeightMismatch(_)), "{err}");
    assert!(err.message().contains("mis-shaped encoder.model.encoder.layer.0.intermediate.dense.weight: found [96, 48], expected [100, 48]"), "{err}");
    assert!(
        err.message()
            .contains("mis-shaped encoder.model.encoder.layer.1.output.dense.weight"),
        "{err}"
    );
    assert_dir_has_only(&dir, &[]);
}

#[test]
fn default_config_on_tiny_file_is_a_clear_mismatch() {
    let dir = scratch("default");
    let err = expect_err(&tiny("weights.pth"), None, &dir);
    assert!(matches!(err, Error::WeightMismatch(_)), "{err}");
    let m = err.message();
    assert!(m.contains("released StdGEN layout") && m.contains("mis-shaped encoder.model.embeddings.cls_token: found [1, 1, 48], expected [1, 1, 768]"), "{err}");
}
