//! Shared test helpers: reading golden safetensors files.
#![allow(dead_code)]

pub mod diffusion;
pub mod ffi;
pub mod gpu;
pub mod meshcmp;
pub mod ops;
pub mod quality;

use safetensors::{Dtype, SafeTensors};

/// A golden file kept in memory.
pub struct Golden {
    bytes: Vec<u8>,
}

/// Path of a file of the golden data the tests read: the repository's copy `tests/data/golden/` of the
/// shared reference data (`tests/golden_copy.rs` fails if the two drift apart).
pub fn golden_path(rel: &str) -> String {
    format!("{}/tests/data/golden/{rel}", env!("CARGO_MANIFEST_DIR"))
}

impl Golden {
    /// Reads `tests/data/golden/<rel>`.
    pub fn open(rel: &str) -> Golden {
        let path = golden_path(rel);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
        Golden { bytes }
    }

    fn st(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("valid safetensors")
    }

    /// Names of every tensor, sorted.
    pub fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = self.st().names().into_iter().map(String::from).collect();
        n.sort();
        n
    }

    /// Shape of tensor `name`.
    pub fn shape(&self, name: &str) -> Vec<usize> {
        self.st()
            .tensor(name)
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .shape()
            .to_vec()
    }

    fn raw(&self, name: &str, dtype: Dtype) -> Vec<u8> {
        let st = self.st();
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t.dtype(), dtype, "{name}: dtype");
        t.data().to_vec()
    }

    /// Tensor `name` as f32 (must be F32).
    pub fn f32(&self, name: &str) -> Vec<f32> {
        self.raw(name, Dtype::F32)
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    /// Tensor `name` as i64 (must be I64).
    pub fn i64(&self, name: &str) -> Vec<i64> {
        self.raw(name, Dtype::I64)
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    /// Tensor `name` as i32 (must be I32).
    pub fn i32(&self, name: &str) -> Vec<i32> {
        self.raw(name, Dtype::I32)
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    /// Tensor `name` as u8 (must be U8).
    pub fn u8(&self, name: &str) -> Vec<u8> {
        self.raw(name, Dtype::U8)
    }

    /// Tensor `name` (F32) grouped into rows of `N`.
    pub fn rows<const N: usize>(&self, name: &str) -> Vec<[f32; N]> {
        let v = self.f32(name);
        assert_eq!(v.len() % N, 0, "{name}: not a multiple of {N}");
        v.chunks_exact(N).map(|c| c.try_into().unwrap()).collect()
    }
}

/// The tiny reference model's configuration (`slrm_tiny/config.json`).
pub fn tiny_config() -> stdgen::nn::config::ModelConfig {
    stdgen::nn::config::ModelConfig::from_config_file(std::path::Path::new(&golden_path(
        "slrm_tiny/config.json",
    )))
    .unwrap()
}

/// The tiny reference model's weights (`slrm_tiny/weights.safetensors`, LoRA unmerged).
pub fn tiny_weights() -> stdgen::nn::weights::Weights {
    stdgen::nn::weights::Weights::open_with_config(
        std::path::Path::new(&golden_path("slrm_tiny/weights.safetensors")),
        tiny_config(),
    )
    .unwrap()
}

/// The last bias of the decoder's sdf head: the reference's forced empty-shape cases (`fixpos_*`, `fixneg_*`)
/// ran with it shifted by +100 / -100 (`config.json: forced_empty_fix_cases.*.net_sdf_last_bias_shift`).
pub const NET_SDF_LAST_BIAS: &str = "synthesizer.decoder.net_sdf.6.bias";

/// The golden prefixes of the forced empty-shape cases and their net_sdf bias shift.
pub const FORCED_CASES: [(&str, f32); 2] = [("fixpos", 100.0), ("fixneg", -100.0)];

/// The tiny reference weights with `shift` added (in f32) to [`NET_SDF_LAST_BIAS`], as the reference built its
/// forced empty-shape cases: the network then computes their sdf itself, rounding included. Written to a
/// fresh file in Cargo's scratch folder (tests of one binary run in parallel).
pub fn tiny_weights_sdf_shifted(shift: f32) -> stdgen::nn::weights::Weights {
    use safetensors::tensor::TensorView;
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let bytes = std::fs::read(golden_path("slrm_tiny/weights.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut found = false;
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(name, t)| {
            assert_eq!(t.dtype(), Dtype::F32, "{name}");
            let mut d = t.data().to_vec();
            if name == NET_SDF_LAST_BIAS {
                found = true;
                for c in d.chunks_exact_mut(4) {
                    let v = f32::from_le_bytes(c.try_into().unwrap()) + shift;
                    c.copy_from_slice(&v.to_le_bytes());
                }
            }
            (name, t.shape().to_vec(), d)
        })
        .collect();
    assert!(found, "{NET_SDF_LAST_BIAS} not in the weights");
    let views: Vec<(String, TensorView<'_>)> = data
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), d).unwrap(),
            )
        })
        .collect();
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!(
        "tiny-sdf-shift{shift}-{}-{}.safetensors",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    safetensors::serialize_to_file(views, None, &path).unwrap();
    stdgen::nn::weights::Weights::open_with_config(&path, tiny_config()).unwrap()
}

/// `||a - b||_2 / ||b||_2` in f64; a NaN/inf in `a` fails.
pub fn rel_err(name: &str, a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "{name}: length");
    assert!(a.iter().all(|v| v.is_finite()), "{name}: non-finite value");
    let (mut num, mut den) = (0f64, 0f64);
    for (&x, &y) in a.iter().zip(b) {
        num += (f64::from(x) - f64::from(y)).powi(2);
        den += f64::from(y).powi(2);
    }
    (num / den.max(1e-300)).sqrt()
}

/// Names of every intermediate the forward pass records for `cfg`, as in the golden case.
pub fn forward_names(cfg: &stdgen::nn::config::ModelConfig) -> Vec<String> {
    let mut n: Vec<String> = [
        "enc_pixel_values",
        "enc_patch_proj",
        "enc_pos_embed_interp",
        "enc_embeddings",
        "enc_camera_embeddings",
        "enc_adaln_input",
    ]
    .map(String::from)
    .to_vec();
    for i in 0..cfg.vit_layers {
        n.push(format!("enc_layer{i}_adaln"));
        n.push(format!("enc_layer{i}_out"));
    }
    n.push("enc_last_hidden_state".into());
    n.push("tr_image_feats".into());
    for s in ["norm1", "cross_attn", "norm2", "self_attn", "norm3", "mlp"] {
        n.push(format!("tr_layer0_{s}"));
    }
    for i in 0..cfg.transformer_layers {
        n.push(format!("tr_layer{i}_out"));
    }
    for s in ["tr_norm_out", "tr_deconv_out", "planes"] {
        n.push(s.into());
    }
    n
}
