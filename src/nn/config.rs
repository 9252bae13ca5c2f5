//! The S-LRM hyper-parameters, and the state_dict layout they imply.
//!
//! Shapes alone cannot tell head counts, epsilons, LoRA scale or the grid, so the config travels with the
//! weights (JSON in the safetensors `__metadata__`, see [`METADATA_KEY`]). The JSON is versioned so that a
//! future layout change is refused instead of misread.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// Value of the `format` field of a serialised [`ModelConfig`].
pub const CONFIG_FORMAT: &str = "stdgen-model";
/// The only config version this build understands.
pub const CONFIG_VERSION: u32 = 1;
/// Key of the safetensors `__metadata__` entry that holds the config JSON.
pub const METADATA_KEY: &str = "stdgen_config";
/// Key of the safetensors `__metadata__` entry that says whether LoRA was merged (`"true"` / `"false"`).
pub const LORA_MERGED_KEY: &str = "lora_merged";

/// Output widths of the five decoder MLPs, fixed by the reference code (not configurable there).
const DECODER_HEADS: [(&str, usize); 5] = [
    ("net_sdf", 1),
    ("net_rgb", 3),
    ("net_deformation", 3),
    ("net_weight", 21),
    ("semantic_net", 4),
];

/// Every hyper-parameter of the StdGEN S-LRM (MeshSLRM) that the forward pass needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Always [`CONFIG_FORMAT`].
    pub format: String,
    /// Always [`CONFIG_VERSION`].
    pub version: u32,
    /// ViT hidden width (also the condition width of the transformer).
    pub vit_hidden: usize,
    /// Number of ViT layers.
    pub vit_layers: usize,
    /// Number of ViT attention heads.
    pub vit_heads: usize,
    /// ViT MLP width.
    pub vit_intermediate: usize,
    /// ViT patch size in pixels.
    pub vit_patch_size: usize,
    /// Image size the ViT position table was made for (its table is `(native/patch)^2 + 1` long).
    pub vit_native_image_size: usize,
    /// Input channels of the patch convolution.
    pub vit_channels: usize,
    /// LayerNorm epsilon of the ViT.
    pub vit_layer_norm_eps: f64,
    /// Side of the square input views in pixels. Not derivable from the weights or the reference kwargs
    /// (320 for the released model against a 224 native table; 64 for the tiny golden model against 32).
    pub input_image_size: usize,
    /// Width of the camera vector fed to the camera embedder (3x4 c2w + fx, fy, cx, cy).
    pub camera_dim: usize,
    /// Triplane transformer width.
    pub transformer_dim: usize,
    /// Number of transformer blocks.
    pub transformer_layers: usize,
    /// Number of transformer attention heads.
    pub transformer_heads: usize,
    /// Width of the condition tokens (the ViT hidden width).
    pub transformer_cond_dim: usize,
    /// MLP width of a transformer block (4 x dim in the reference).
    pub transformer_mlp_dim: usize,
    /// LayerNorm epsilon of norm1..norm3 inside a block.
    pub transformer_block_ln_eps: f64,
    /// LayerNorm epsilon of the final transformer norm.
    pub transformer_final_ln_eps: f64,
    /// Side of each plane of learned tokens.
    pub triplane_low_res: usize,
    /// Side of each output plane (after the 2x deconvolution).
    pub triplane_high_res: usize,
    /// Channels per output plane.
    pub triplane_dim: usize,
    /// LoRA rank r.
    pub lora_rank: usize,
    /// LoRA scale (lora_alpha / r, with lora_alpha = 1).
    pub lora_scale: f64,
    /// Hidden width of the decoder MLPs.
    pub decoder_hidden_dim: usize,
    /// Number of Linear layers per decoder MLP.
    pub decoder_layers: usize,
    /// FlexiCubes grid resolution along x and y.
    pub grid_res_xy: usize,
    /// FlexiCubes grid resolution along z.
    pub grid_res_z: usize,
    /// Extent of the grid box along x and y.
    pub grid_scale_xy: f64,
    /// Extent of the grid box along z.
    pub grid_scale_z: f64,
}

/// One LoRA-adapted weight: its base key and the A / B factor keys.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoraTarget {
    /// Key of the base weight `W` (`[out, in]`).
    pub base: String,
    /// Key of `A` (`[r, in]`).
    pub a: String,
    /// Key of `B` (`[out, r]`).
    pub b: String,
}

impl ModelConfig {
    /// The released StdGEN configuration (configs/mesh-slrm-infer.yaml + DINO ViT-B/16).
    pub fn stdgen() -> Self {
        ModelConfig {
            format: CONFIG_FORMAT.to_string(),
            version: CONFIG_VERSION,
            vit_hidden: 768,
            vit_layers: 12,
            vit_heads: 12,
            vit_intermediate: 3072,
            vit_patch_size: 16,
            vit_native_image_size: 224,
            vit_channels: 3,
            vit_layer_norm_eps: 1e-12,
            input_image_size: 320,
            camera_dim: 16,
            transformer_dim: 1024,
            transformer_layers: 16,
            transformer_heads: 16,
            transformer_cond_dim: 768,
            transformer_mlp_dim: 4096,
            transformer_block_ln_eps: 1e-5,
            transformer_final_ln_eps: 1e-6,
            triplane_low_res: 32,
            triplane_high_res: 64,
            triplane_dim: 80,
            lora_rank: 128,
            lora_scale: 1.0 / 128.0,
            decoder_hidden_dim: 64,
            decoder_layers: 4,
            grid_res_xy: 100,
            grid_res_z: 150,
            grid_scale_xy: 1.4,
            grid_scale_z: 2.1,
        }
    }

    /// Builds a config from the reference code's `MeshSLRM(**meshslrm_kwargs)` and the HF `ViTConfig` objects.
    ///
    /// The input size is not part of either object; it is read from an `input_image_size` field of
    /// `meshslrm_kwargs` or `vit_config` when present and is otherwise 320, what StdGEN's inference resizes
    /// views to. [`ModelConfig::from_config_file`] can also derive it from a golden config file.
    pub fn from_reference_json(meshslrm_kwargs: &Value, vit_config: &Value) -> Result<Self> {
        let m = |k: &str| get_usize(meshslrm_kwargs, "meshslrm_kwargs", k);
        let v = |k: &str| get_usize(vit_config, "vit_config", k);
        let rank = m("lora_rank")?;
        if rank == 0 {
            return Err(Error::invalid(
                "meshslrm_kwargs.lora_rank is 0; stdgen needs the LoRA model",
            ));
        }
        let hidden = v("hidden_size")?;
        let feat = m("encoder_feat_dim")?;
        if feat != hidden {
            return Err(Error::invalid(format!(
                "meshslrm_kwargs.encoder_feat_dim {feat} differs from vit_config.hidden_size {hidden}"
            )));
        }
        let dim = m("transformer_dim")?;
        let input_image_size = match opt_usize(meshslrm_kwargs, "input_image_size")
            .or_else(|| opt_usize(vit_config, "input_image_size"))
        {
            Some(s) => s,
            None => ModelConfig::stdgen().input_image_size,
        };
        let cfg = ModelConfig {
            format: CONFIG_FORMAT.to_string(),
            version: CONFIG_VERSION,
            vit_hidden: hidden,
            vit_layers: v("num_hidden_layers")?,
            vit_heads: v("num_attention_heads")?,
            vit_intermediate: v("intermediate_size")?,
            vit_patch_size: v("patch_size")?,
            vit_native_image_size: v("image_size")?,
            vit_channels: opt_usize(vit_config, "num_channels").unwrap_or(3),
            vit_layer_norm_eps: get_f64(vit_config, "vit_config", "layer_norm_eps")?,
            input_image_size,
            camera_dim: 16,
            transformer_dim: dim,
            transformer_layers: m("transformer_layers")?,
            transformer_heads: m("transformer_heads")?,
            transformer_cond_dim: feat,
            transformer_mlp_dim: 4 * dim,
            transformer_block_ln_eps: 1e-5,
            transformer_final_ln_eps: 1e-6,
            triplane_low_res: m("triplane_low_res")?,
            triplane_high_res: m("triplane_high_res")?,
            triplane_dim: m("triplane_dim")?,
            lora_rank: rank,
            lora_scale: 1.0 / rank as f64,
            decoder_hidden_dim: 64,
            decoder_layers: 4,
            grid_res_xy: m("grid_res_xy")?,
            grid_res_z: m("grid_res_z")?,
            grid_scale_xy: get_f64(meshslrm_kwargs, "meshslrm_kwargs", "grid_scale_xy")?,
            grid_scale_z: get_f64(meshslrm_kwargs, "meshslrm_kwargs", "grid_scale_z")?,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a JSON file holding `meshslrm_kwargs` and `vit_config` objects (like `golden/slrm_tiny/config.json`).
    ///
    /// The input size comes from a top-level `input_image_size`, else from
    /// `interpolate_pos_encoding.input_grid` x patch size (the golden files record the grid they fed), else as in
    /// [`ModelConfig::from_reference_json`].
    pub fn from_config_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path.display(), e))?;
        let root: Value = serde_json::from_str(&text)
            .map_err(|e| Error::format(format!("{}: not JSON: {e}", path.display())))?;
        let field = |k: &str| {
            root.get(k)
                .ok_or_else(|| Error::format(format!("{}: no `{k}` object", path.display())))
        };
        let mut cfg = Self::from_reference_json(field("meshslrm_kwargs")?, field("vit_config")?)?;
        if let Some(s) = opt_usize(&root, "input_image_size") {
            cfg.input_image_size = s;
        } else if let Some(g) = root
            .get("interpolate_pos_encoding")
            .and_then(|o| opt_usize(o, "input_grid"))
        {
            cfg.input_image_size = g * cfg.vit_patch_size;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses the versioned JSON form (as stored in the safetensors metadata); refuses other formats/versions.
    pub fn from_json_str(s: &str) -> Result<Self> {
        let v: Value = serde_json::from_str(s)
            .map_err(|e| Error::format(format!("model config is not JSON: {e}")))?;
        let format = v.get("format").and_then(Value::as_str);
        if format != Some(CONFIG_FORMAT) {
            return Err(Error::format(format!(
                "model config format is {format:?}, expected \"{CONFIG_FORMAT}\""
            )));
        }
        let version = v.get("version").and_then(Value::as_u64);
        if version != Some(u64::from(CONFIG_VERSION)) {
            return Err(Error::format(format!(
                "model config version {version:?} is not supported (this build reads version {CONFIG_VERSION})"
            )));
        }
        let cfg: ModelConfig =
            serde_json::from_value(v).map_err(|e| Error::format(format!("model config: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The versioned JSON form.
    pub fn to_json_string(&self) -> String {
        // Serialising a struct of numbers and strings cannot fail; fall back to an empty object to stay panic-free.
        serde_json::to_string(self).unwrap_or_else(|_| "{}".to_string())
    }

    /// Checks the relations the forward pass relies on (divisibility, non-zero sizes).
    pub fn validate(&self) -> Result<()> {
        let nonzero = [
            ("vit_hidden", self.vit_hidden),
            ("vit_layers", self.vit_layers),
            ("vit_heads", self.vit_heads),
            ("vit_intermediate", self.vit_intermediate),
            ("vit_patch_size", self.vit_patch_size),
            ("vit_native_image_size", self.vit_native_image_size),
            ("input_image_size", self.input_image_size),
            ("transformer_dim", self.transformer_dim),
            ("transformer_heads", self.transformer_heads),
            ("triplane_low_res", self.triplane_low_res),
            ("triplane_dim", self.triplane_dim),
            ("lora_rank", self.lora_rank),
            ("decoder_hidden_dim", self.decoder_hidden_dim),
            ("decoder_layers", self.decoder_layers),
        ];
        for (name, v) in nonzero {
            if v == 0 {
                return Err(Error::invalid(format!("model config: {name} is 0")));
            }
        }
        let divides = [
            ("vit_hidden", self.vit_hidden, "vit_heads", self.vit_heads),
            (
                "transformer_dim",
                self.transformer_dim,
                "transformer_heads",
                self.transformer_heads,
            ),
            (
                "vit_native_image_size",
                self.vit_native_image_size,
                "vit_patch_size",
                self.vit_patch_size,
            ),
            (
                "input_image_size",
                self.input_image_size,
                "vit_patch_size",
                self.vit_patch_size,
            ),
        ];
        for (a, av, b, bv) in divides {
            if av % bv != 0 {
                return Err(Error::invalid(format!(
                    "model config: {a} {av} is not a multiple of {b} {bv}"
                )));
            }
        }
        if self.triplane_high_res != 2 * self.triplane_low_res {
            return Err(Error::invalid(format!(
                "model config: triplane_high_res {} must be 2 x triplane_low_res {} (stride-2 deconvolution)",
                self.triplane_high_res, self.triplane_low_res
            )));
        }
        Ok(())
    }

    /// The LoRA-adapted weights of every transformer block, in block order.
    pub fn lora_targets(&self) -> Vec<LoraTarget> {
        let mut out = Vec::new();
        for l in 0..self.transformer_layers {
            let cross = format!("transformer.layers.{l}.cross_attn");
            let slf = format!("transformer.layers.{l}.self_attn");
            for (attn, base, name) in [
                (&cross, "q_proj_weight", "q"),
                (&cross, "k_proj_weight", "k"),
                (&cross, "v_proj_weight", "v"),
                (&cross, "out_proj.weight", "o"),
                (&slf, "in_proj_weight", "qkv"),
                (&slf, "out_proj.weight", "o"),
            ] {
                out.push(LoraTarget {
                    base: format!("{attn}.{base}"),
                    a: format!("{attn}.{name}_lora_A"),
                    b: format!("{attn}.{name}_lora_B"),
                });
            }
        }
        out
    }

    /// Every state_dict key and shape this config implies, in the reference state_dict order.
    pub fn expected_layout(&self) -> Vec<(String, Vec<usize>)> {
        let mut t: Vec<(String, Vec<usize>)> = Vec::new();
        let mut add = |k: String, s: &[usize]| t.push((k, s.to_vec()));
        let h = self.vit_hidden;
        let p = self.vit_patch_size;
        let native = self.vit_native_image_size / p;
        let e = "encoder.model";
        add(format!("{e}.embeddings.cls_token"), &[1, 1, h]);
        add(
            format!("{e}.embeddings.position_embeddings"),
            &[1, native * native + 1, h],
        );
        add(
            format!("{e}.embeddings.patch_embeddings.projection.weight"),
            &[h, self.vit_channels, p, p],
        );
        add(
            format!("{e}.embeddings.patch_embeddings.projection.bias"),
            &[h],
        );
        let im = self.vit_intermediate;
        for l in 0..self.vit_layers {
            let b = format!("{e}.encoder.layer.{l}");
            for n in ["query", "key", "value"] {
                add(format!("{b}.attention.attention.{n}.weight"), &[h, h]);
                add(format!("{b}.attention.attention.{n}.bias"), &[h]);
            }
            add(format!("{b}.attention.output.dense.weight"), &[h, h]);
            add(format!("{b}.attention.output.dense.bias"), &[h]);
            add(format!("{b}.intermediate.dense.weight"), &[im, h]);
            add(format!("{b}.intermediate.dense.bias"), &[im]);
            add(format!("{b}.output.dense.weight"), &[h, im]);
            add(format!("{b}.output.dense.bias"), &[h]);
            for n in ["layernorm_before", "layernorm_after"] {
                add(format!("{b}.{n}.weight"), &[h]);
                add(format!("{b}.{n}.bias"), &[h]);
            }
            add(format!("{b}.adaLN_modulation.1.weight"), &[4 * h, h]);
            add(format!("{b}.adaLN_modulation.1.bias"), &[4 * h]);
        }
        add(format!("{e}.layernorm.weight"), &[h]);
        add(format!("{e}.layernorm.bias"), &[h]);
        add(
            "encoder.camera_embedder.0.weight".into(),
            &[h, self.camera_dim],
        );
        add("encoder.camera_embedder.0.bias".into(), &[h]);
        add("encoder.camera_embedder.2.weight".into(), &[h, h]);
        add("encoder.camera_embedder.2.bias".into(), &[h]);

        let d = self.transformer_dim;
        let c = self.transformer_cond_dim;
        let r = self.lora_rank;
        let lo = self.triplane_low_res;
        add("transformer.pos_embed".into(), &[1, 3 * lo * lo, d]);
        for l in 0..self.transformer_layers {
            let b = format!("transformer.layers.{l}");
            let norm = |add: &mut dyn FnMut(String, &[usize]), n: &str| {
                add(format!("{b}.{n}.weight"), &[d]);
                add(format!("{b}.{n}.bias"), &[d]);
            };
            norm(&mut add, "norm1");
            let x = format!("{b}.cross_attn");
            add(format!("{x}.q_proj_weight"), &[d, d]);
            add(format!("{x}.k_proj_weight"), &[d, c]);
            add(format!("{x}.v_proj_weight"), &[d, c]);
            // loratorch registers o first, then q, k, v.
            for (n, inp) in [("o", d), ("q", d), ("k", c), ("v", c)] {
                add(format!("{x}.{n}_lora_A"), &[r, inp]);
                add(format!("{x}.{n}_lora_B"), &[d, r]);
            }
            add(format!("{x}.out_proj.weight"), &[d, d]);
            norm(&mut add, "norm2");
            let s = format!("{b}.self_attn");
            add(format!("{s}.in_proj_weight"), &[3 * d, d]);
            add(format!("{s}.o_lora_A"), &[r, d]);
            add(format!("{s}.o_lora_B"), &[d, r]);
            add(format!("{s}.qkv_lora_A"), &[r, d]);
            add(format!("{s}.qkv_lora_B"), &[3 * d, r]);
            add(format!("{s}.out_proj.weight"), &[d, d]);
            norm(&mut add, "norm3");
            let m = self.transformer_mlp_dim;
            add(format!("{b}.mlp.0.weight"), &[m, d]);
            add(format!("{b}.mlp.0.bias"), &[m]);
            add(format!("{b}.mlp.3.weight"), &[d, m]);
            add(format!("{b}.mlp.3.bias"), &[d]);
        }
        add("transformer.norm.weight".into(), &[d]);
        add("transformer.norm.bias".into(), &[d]);
        add(
            "transformer.deconv.weight".into(),
            &[d, self.triplane_dim, 2, 2],
        );
        add("transformer.deconv.bias".into(), &[self.triplane_dim]);

        let feat = 3 * self.triplane_dim;
        let hid = self.decoder_hidden_dim;
        for (net, out) in DECODER_HEADS {
            // net_weight sees the features of the 8 cube corners at once.
            let input = if net == "net_weight" { 8 * feat } else { feat };
            for i in 0..self.decoder_layers {
                let fin = if i == 0 { input } else { hid };
                let fout = if i + 1 == self.decoder_layers {
                    out
                } else {
                    hid
                };
                add(
                    format!("synthesizer.decoder.{net}.{}.weight", 2 * i),
                    &[fout, fin],
                );
                add(format!("synthesizer.decoder.{net}.{}.bias", 2 * i), &[fout]);
            }
        }
        t
    }
}

fn get_usize(obj: &Value, what: &str, key: &str) -> Result<usize> {
    opt_usize(obj, key).ok_or_else(|| {
        Error::format(format!(
            "{what}.{key} is missing or not a non-negative integer"
        ))
    })
}

fn opt_usize(obj: &Value, key: &str) -> Option<usize> {
    obj.get(key)
        .and_then(Value::as_u64)
        .and_then(|v| usize::try_from(v).ok())
}

fn get_f64(obj: &Value, what: &str, key: &str) -> Result<f64> {
    obj.get(key)
        .and_then(Value::as_f64)
        .ok_or_else(|| Error::format(format!("{what}.{key} is missing or not a number")))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/golden");

    #[test]
    fn stdgen_layout_equals_released_719_keys() {
        let text = std::fs::read_to_string(format!("{GOLDEN}/stdgen_full_layout.json")).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        let want: Vec<(String, Vec<usize>)> = v["keys"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                let shape = e["shape"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_u64().unwrap() as usize);
                (e["key"].as_str().unwrap().to_string(), shape.collect())
            })
            .collect();
        assert_eq!(want.len(), 719);
        let got = ModelConfig::stdgen().expected_layout();
        assert_eq!(got, want);
        let params: usize = got.iter().map(|(_, s)| s.iter().product::<usize>()).sum();
        assert_eq!(params, 406_993_200);
    }

    #[test]
    fn released_reference_json_gives_stdgen_config() {
        let text = std::fs::read_to_string(format!("{GOLDEN}/stdgen_full_layout.json")).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        let cfg =
            ModelConfig::from_reference_json(&v["meshslrm_kwargs"], &v["vit_config"]).unwrap();
        assert_eq!(cfg, ModelConfig::stdgen());
    }

    #[test]
    fn tiny_config_file_reads_input_size_from_pos_grid() {
        let cfg =
            ModelConfig::from_config_file(Path::new(&format!("{GOLDEN}/slrm_tiny/config.json")))
                .unwrap();
        assert_eq!(cfg.input_image_size, 64);
        assert_eq!(cfg.vit_native_image_size, 32);
        assert_eq!(cfg.lora_scale, 0.25);
        assert_eq!((cfg.grid_res_xy, cfg.grid_res_z), (8, 12));
    }

    #[test]
    fn json_round_trip_and_version_check() {
        let cfg = ModelConfig::stdgen();
        let s = cfg.to_json_string();
        assert_eq!(ModelConfig::from_json_str(&s).unwrap(), cfg);
        let bad = s.replace("\"version\":1", "\"version\":2");
        let err = ModelConfig::from_json_str(&bad).unwrap_err();
        assert!(err.message().contains("version"), "{err}");
        let bad = s.replace(CONFIG_FORMAT, "other");
        assert!(ModelConfig::from_json_str(&bad)
            .unwrap_err()
            .message()
            .contains("format"));
    }
}
