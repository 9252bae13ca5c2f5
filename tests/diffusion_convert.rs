//! `stdgen convert --stage multiview|canonicalize` on the tiny golden checkpoint folders: from the
//! `.bin` copies (CRC-checked) and from safetensors, float32 bit-identical to the source and float16 the
//! rounded source, the output loading as a pipeline; refusals (existing output, missing component,
//! mis-shaped weights, a flipped byte in a record, no prompt embeddings) named, with nothing written.

mod support;

use safetensors::{Dtype, SafeTensors};
use std::path::{Path, PathBuf};
use std::process::Command;
use stdgen::nn::diffusion::convert::{
    convert_pipeline, ConvertPrecision, PipelineConvertOptions, PipelineStage,
};
use stdgen::nn::diffusion::unet_config::UNetConfig;
use stdgen::nn::diffusion::{MultiviewPipeline, WeightPrecision};
use support::golden_path;
use support::gpu::with_gpu;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stdgen-dconvert-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A copy of a golden pipeline folder without the files `drop` names (relative paths).
fn copy_without(src: &Path, dst: &Path, drop: &[&str]) {
    support::diffusion::copy_tree(src, dst, &|r| !drop.iter().any(|d| Path::new(d) == r));
}

fn tensors(path: &Path) -> Vec<(String, Dtype, Vec<usize>, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut v: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, t.dtype(), t.shape().to_vec(), t.data().to_vec()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn opts(precision: ConvertPrecision) -> PipelineConvertOptions {
    PipelineConvertOptions {
        precision,
        prompt_embeds: None,
    }
}

#[test]
fn multiview_converts_from_bin_and_safetensors_and_loads() {
    let d = tmp("mv");
    let src = d.join("src");
    // The UNet and image encoder only as .bin (CRC-checked records), the rest as safetensors.
    copy_without(
        Path::new(&golden_path("mv_tiny")),
        &src,
        &[
            "unet/diffusion_pytorch_model.safetensors",
            "image_encoder/model.safetensors",
        ],
    );
    std::fs::copy(
        golden_path("mv_tiny/image_normalizer/diffusion_pytorch_model.safetensors"),
        src.join("image_normalizer/diffusion_pytorch_model.safetensors"),
    )
    .unwrap();
    // Without prompt embeddings: refused, nothing written.
    let out = d.join("out32");
    let err = convert_pipeline(
        PipelineStage::Multiview,
        &src,
        &out,
        &opts(ConvertPrecision::Auto),
    )
    .unwrap_err();
    assert!(err.message().contains("prompt_embeds.safetensors"), "{err}");
    assert!(!out.exists());
    support::diffusion::write_prompt_embeds(&src);
    // float32 through the CLI: every tensor bit-identical to the golden safetensors.
    let r = Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(["convert", "--stage", "multiview"])
        .arg(&src)
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("unet") && err.contains("float32"), "{err}");
    for (comp, file) in [
        ("unet", "diffusion_pytorch_model.safetensors"),
        ("vae", "diffusion_pytorch_model.safetensors"),
        ("image_encoder", "model.safetensors"),
    ] {
        let got = tensors(&out.join(comp).join(file));
        let want = tensors(Path::new(&golden_path(&format!("mv_tiny/{comp}/{file}"))));
        assert_eq!(got.len(), want.len(), "{comp}: tensor count");
        for (a, b) in got.iter().zip(&want) {
            assert_eq!(a, b, "{comp}: tensor {}", a.0);
        }
    }
    assert!(out.join("scheduler/scheduler_config.json").is_file());
    assert!(out
        .join("image_noising_scheduler/scheduler_config.json")
        .is_file());
    assert!(out.join("stdgen_pipeline.json").is_file());
    // float16: every UNet tensor is the rounded source.
    let out16 = d.join("out16");
    let report = convert_pipeline(
        PipelineStage::Multiview,
        &src,
        &out16,
        &opts(ConvertPrecision::Float16),
    )
    .unwrap();
    assert!(report.half);
    let got = tensors(&out16.join("unet/diffusion_pytorch_model.safetensors"));
    let want = tensors(Path::new(&golden_path(
        "mv_tiny/unet/diffusion_pytorch_model.safetensors",
    )));
    for (a, b) in got.iter().zip(&want) {
        assert_eq!(a.1, Dtype::F16, "{}", a.0);
        let w: Vec<f32> = bytemuck::pod_collect_to_vec(&b.3);
        let h: Vec<u16> = bytemuck::pod_collect_to_vec(&a.3);
        assert!(
            w.iter()
                .zip(&h)
                .all(|(x, y)| half::f16::from_f32(*x).to_bits() == *y),
            "{}: not the f16 rounding of the source",
            a.0
        );
    }
    // On the device, the weights follow the folder by default: the float16 folder's conv and Linear
    // weights stay float16 (half the bytes; biases and norms are f32 either way), and either folder
    // gives the same bytes when the precision is forced.
    with_gpu(|gpu| {
        let f32_bytes = MultiviewPipeline::load(gpu, &out)
            .unwrap()
            .unet_weight_bytes();
        let mv = MultiviewPipeline::load(gpu, &out16).unwrap();
        assert!(mv.has_prompts());
        let stored = mv.unet_weight_bytes();
        assert!(
            stored * 100 > f32_bytes * 45 && stored * 100 < f32_bytes * 55,
            "float16 folder: {stored} bytes on the device, float32 folder {f32_bytes}"
        );
        let widened = MultiviewPipeline::load_with(gpu, &out16, WeightPrecision::F32).unwrap();
        assert_eq!(widened.unet_weight_bytes(), f32_bytes);
        let halved = MultiviewPipeline::load_with(gpu, &out, WeightPrecision::F16).unwrap();
        assert_eq!(halved.unet_weight_bytes(), stored);
    });
    // The output exists now: refused.
    let err = convert_pipeline(
        PipelineStage::Multiview,
        &src,
        &out,
        &opts(ConvertPrecision::Auto),
    )
    .unwrap_err();
    assert!(err.message().contains("exists already"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn canonicalize_converts_the_released_layout_and_refusals_leave_nothing() {
    let d = tmp("canon");
    let src = d.join("src");
    // As released: the image encoder exists only as pytorch_model.bin.
    copy_without(
        Path::new(&golden_path("canon_tiny")),
        &src,
        &["image_encoder/model.safetensors"],
    );
    let out = d.join("out");
    let report = convert_pipeline(
        PipelineStage::Canonicalize,
        &src,
        &out,
        &opts(ConvertPrecision::Float16),
    )
    .unwrap();
    assert!(report.half);
    let names: Vec<&str> = report.components.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(
        names,
        ["unet", "ref_unet", "vae", "image_encoder", "text_encoder"]
    );
    assert!(out.join("tokenizer/vocab.json").is_file());
    with_gpu(|gpu| {
        stdgen::nn::diffusion::CanonicalizePipeline::load(gpu, &out).unwrap();
    });
    // A flipped byte inside a .bin record: a CRC error naming the record; nothing written.
    let bin = src.join("image_encoder/pytorch_model.bin");
    let mut bytes = std::fs::read(&bin).unwrap();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes.clone())).unwrap();
    let (start, size) = (0..zip.len())
        .map(|i| {
            let f = zip.by_index(i).unwrap();
            (f.name().to_string(), f.data_start(), f.compressed_size())
        })
        .filter(|(n, _, _)| n.contains("/data/"))
        .max_by_key(|x| x.2)
        .map(|(_, s, z)| (s, z))
        .unwrap();
    bytes[(start + size / 2) as usize] ^= 0x10;
    std::fs::write(&bin, &bytes).unwrap();
    let out2 = d.join("out2");
    let err = convert_pipeline(
        PipelineStage::Canonicalize,
        &src,
        &out2,
        &opts(ConvertPrecision::Auto),
    )
    .unwrap_err();
    assert!(err.to_string().to_lowercase().contains("crc"), "{err}");
    assert!(!out2.exists());
    let leftovers: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("stdgen-tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // A missing component and mis-shaped weights (the config no longer matches the file).
    std::fs::write(
        &bin,
        std::fs::read(golden_path("canon_tiny/image_encoder/pytorch_model.bin")).unwrap(),
    )
    .unwrap();
    std::fs::remove_dir_all(src.join("vae")).unwrap();
    let err = convert_pipeline(
        PipelineStage::Canonicalize,
        &src,
        &out2,
        &opts(ConvertPrecision::Auto),
    )
    .unwrap_err();
    assert!(err.message().contains("missing component vae"), "{err}");
    copy_without(
        Path::new(&golden_path("canon_tiny/vae")),
        &src.join("vae"),
        &[],
    );
    let cfg = std::fs::read_to_string(src.join("unet/config.json")).unwrap();
    std::fs::write(
        src.join("unet/config.json"),
        cfg.replace("\"cross_attention_dim\": 24", "\"cross_attention_dim\": 32"),
    )
    .unwrap();
    let err = convert_pipeline(
        PipelineStage::Canonicalize,
        &src,
        &out2,
        &opts(ConvertPrecision::Auto),
    )
    .unwrap_err();
    assert!(matches!(err, stdgen::Error::WeightMismatch(_)), "{err:?}");
    assert!(
        err.message().contains("mis-shaped") && err.message().contains("attn2.to_k"),
        "{err}"
    );
    assert!(!out2.exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// Parameters of the UNet layout `cfg` implies (the multi-view regressors at the original's width).
fn unet_parameters(cfg: &UNetConfig) -> usize {
    cfg.expected_layout(1280)
        .iter()
        .map(|(_, s)| s.iter().product::<usize>())
        .sum()
}

/// The default storage of a conversion is float16 at the released sizes and float32 for the tiny test
/// pipelines: the full-size configurations (stdgen_diffusion_full/layout.json, confirmed against the
/// released file sizes) parse, imply exactly the released parameter counts, and cross the threshold.
#[test]
fn full_size_pipelines_convert_to_float16_by_default() {
    let text = std::fs::read_to_string(golden_path("stdgen_diffusion_full/layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    for comp in ["multiview_unet", "canonicalize_unet"] {
        let c = &layout["components"][comp];
        // The layout records the constructor arguments; a checkpoint's config.json also names the class.
        let mut config = c["config"].clone();
        config["_class_name"] = "UNetMV2DConditionModel".into();
        let cfg = UNetConfig::from_json(&config.to_string(), comp).unwrap();
        let n = unet_parameters(&cfg);
        assert_eq!(Some(n as u64), c["n_parameters"].as_u64(), "{comp}");
        assert!(ConvertPrecision::Auto.half_for(n), "{comp}: {n} parameters");
        assert!(!ConvertPrecision::Float32.half_for(n));
    }
    for case in ["mv_tiny/unet", "canon_tiny/unet"] {
        let cfg = UNetConfig::from_dir(Path::new(&golden_path(case))).unwrap();
        let n = unet_parameters(&cfg);
        assert!(
            !ConvertPrecision::Auto.half_for(n),
            "{case}: {n} parameters"
        );
        assert!(ConvertPrecision::Float16.half_for(n));
    }
}
