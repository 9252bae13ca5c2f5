//! Shared test helpers: reading golden safetensors files.
#![allow(dead_code)]

pub mod gpu;
pub mod meshcmp;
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
