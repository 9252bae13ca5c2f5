//! Weight loading shared by the GPU model and the CPU reference: the S-LRM's parameters as host structs in
//! PyTorch layout, read from [`Weights`] by name, with q/k/v packed for the strided attention and LoRA merged
//! per branch (`W + (1/r) B A`). Both graphs build from these structs, so they see bit-identical weights.

use crate::error::{Error, Result};
use crate::field::{N_CLASSES, N_CUBE_WEIGHTS};
use crate::nn::config::ModelConfig;
use crate::nn::weights::{merge_lora, Weights};

/// A Linear layer in PyTorch layout (`weight [out, in]`).
#[derive(Debug, Clone)]
pub(crate) struct Linear {
    pub(crate) w: Vec<f32>,
    pub(crate) b: Option<Vec<f32>>,
    pub(crate) inp: usize,
    pub(crate) out: usize,
}

impl Linear {
    pub(crate) fn load(w: &Weights, key: &str, bias: bool) -> Result<Self> {
        let shape = w.shape(&format!("{key}.weight"))?.to_vec();
        Self::from_parts(
            key,
            w.f32(&format!("{key}.weight"))?.into_owned(),
            &shape,
            if bias {
                Some(w.f32(&format!("{key}.bias"))?.into_owned())
            } else {
                None
            },
        )
    }

    pub(crate) fn from_parts(
        key: &str,
        w: Vec<f32>,
        shape: &[usize],
        b: Option<Vec<f32>>,
    ) -> Result<Self> {
        let &[out, inp] = shape else {
            return Err(Error::WeightMismatch(format!(
                "{key}: weight shape {shape:?} is not 2-D"
            )));
        };
        if w.len() != out * inp || b.as_ref().is_some_and(|b| b.len() != out) {
            return Err(Error::WeightMismatch(format!(
                "{key}: weight/bias sizes do not match shape {shape:?}"
            )));
        }
        Ok(Linear { w, b, inp, out })
    }
}

/// LayerNorm affine parameters.
#[derive(Debug, Clone)]
pub(crate) struct Norm {
    pub(crate) gamma: Vec<f32>,
    pub(crate) beta: Vec<f32>,
    pub(crate) eps: f32,
}

impl Norm {
    pub(crate) fn load(w: &Weights, key: &str, eps: f64) -> Result<Self> {
        Ok(Norm {
            gamma: w.f32(&format!("{key}.weight"))?.into_owned(),
            beta: w.f32(&format!("{key}.bias"))?.into_owned(),
            eps: eps as f32,
        })
    }
}

/// One camera-modulated ViT layer; q, k, v are packed into one `[3D, D]` projection (rows q | k | v) so one
/// matmul feeds the strided attention.
#[derive(Debug, Clone)]
pub(crate) struct VitLayer {
    pub(crate) ada: Linear,
    pub(crate) ln_before: Norm,
    pub(crate) qkv: Linear,
    pub(crate) attn_out: Linear,
    pub(crate) ln_after: Norm,
    pub(crate) fc1: Linear,
    pub(crate) fc2: Linear,
}

/// The DINO ViT encoder with its camera embedder.
#[derive(Debug, Clone)]
pub(crate) struct Encoder {
    pub(crate) cls: Vec<f32>,
    pub(crate) pos: Vec<f32>,
    pub(crate) patch_w: Vec<f32>,
    pub(crate) patch_b: Vec<f32>,
    pub(crate) cam0: Linear,
    pub(crate) cam2: Linear,
    pub(crate) layers: Vec<VitLayer>,
    pub(crate) final_norm: Norm,
}

/// The LoRA-adapted projections of one transformer block (what a second adapter replaces).
#[derive(Debug, Clone)]
pub(crate) struct Attn {
    pub(crate) cross_q: Linear,
    /// k | v projections of the condition packed as `[2E, Dc]`.
    pub(crate) cross_kv: Linear,
    pub(crate) cross_out: Linear,
    pub(crate) self_qkv: Linear,
    pub(crate) self_out: Linear,
}

/// One triplane transformer block with LoRA merged into its attention weights.
#[derive(Debug, Clone)]
pub(crate) struct Block {
    pub(crate) norm1: Norm,
    pub(crate) norm2: Norm,
    pub(crate) norm3: Norm,
    pub(crate) mlp0: Linear,
    pub(crate) mlp3: Linear,
    pub(crate) attn: Attn,
}

/// The triplane transformer and its deconvolution.
#[derive(Debug, Clone)]
pub(crate) struct Transformer {
    pub(crate) pos_embed: Vec<f32>,
    pub(crate) blocks: Vec<Block>,
    pub(crate) norm: Norm,
    pub(crate) deconv_w: Vec<f32>,
    pub(crate) deconv_b: Vec<f32>,
}

/// A decoder MLP: Linear layers with ReLU between them.
#[derive(Debug, Clone)]
pub(crate) struct Mlp {
    pub(crate) layers: Vec<Linear>,
}

impl Mlp {
    pub(crate) fn load(w: &Weights, net: &str, n_layers: usize) -> Result<Self> {
        let layers = (0..n_layers)
            .map(|i| Linear::load(w, &format!("synthesizer.decoder.{net}.{}", 2 * i), true))
            .collect::<Result<Vec<_>>>()?;
        Ok(Mlp { layers })
    }

    pub(crate) fn out_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.out)
    }
}

/// The five decoder MLPs of the triplane field (OSGDecoder).
#[derive(Debug, Clone)]
pub struct Decoder {
    pub(crate) sdf: Mlp,
    pub(crate) rgb: Mlp,
    pub(crate) deformation: Mlp,
    pub(crate) weight: Mlp,
    pub(crate) semantic: Mlp,
    /// Channels per plane.
    pub(crate) channels: usize,
    /// Resolution of the planes it decodes (`triplane_high_res`).
    pub(crate) res: usize,
    /// `1 / (grid_res_z * 4)` as the reference computes it (a Python float cast to f32).
    pub(crate) deformation_scale: f32,
}

impl Decoder {
    pub(crate) fn load(w: &Weights, cfg: &ModelConfig) -> Result<Self> {
        let n = cfg.decoder_layers;
        let d = Decoder {
            sdf: Mlp::load(w, "net_sdf", n)?,
            rgb: Mlp::load(w, "net_rgb", n)?,
            deformation: Mlp::load(w, "net_deformation", n)?,
            weight: Mlp::load(w, "net_weight", n)?,
            semantic: Mlp::load(w, "semantic_net", n)?,
            channels: cfg.triplane_dim,
            res: cfg.triplane_high_res,
            deformation_scale: (1.0 / (cfg.grid_res_z as f64 * 4.0)) as f32,
        };
        let heads = [
            ("net_sdf", d.sdf.out_dim(), 1),
            ("net_rgb", d.rgb.out_dim(), 3),
            ("net_deformation", d.deformation.out_dim(), 3),
            ("net_weight", d.weight.out_dim(), N_CUBE_WEIGHTS),
            ("semantic_net", d.semantic.out_dim(), N_CLASSES),
        ];
        for (name, got, want) in heads {
            if got != want {
                return Err(Error::WeightMismatch(format!(
                    "synthesizer.decoder.{name}: {got} outputs, expected {want}"
                )));
            }
        }
        Ok(d)
    }
}

/// Which transformer weights a forward pass uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Branch {
    /// The LoRA adapter of the main weights file (StdGEN's only branch).
    #[default]
    Main,
    /// The separately supplied adapter (StdGEN++ face branch), see [`crate::nn::reference::CpuModel::with_adapter`].
    Adapter,
}

fn owned(w: &Weights, key: &str) -> Result<Vec<f32>> {
    Ok(w.f32(key)?.into_owned())
}

pub(crate) fn load_encoder(w: &Weights, cfg: &ModelConfig) -> Result<Encoder> {
    let mut e = load_encoder_base(w, cfg)?;
    for l in 0..cfg.vit_layers {
        e.layers.push(load_vit_layer(w, cfg, l)?);
    }
    Ok(e)
}

/// ViT layer `l` of the encoder.
pub(crate) fn load_vit_layer(w: &Weights, cfg: &ModelConfig, l: usize) -> Result<VitLayer> {
    let eps = cfg.vit_layer_norm_eps;
    let b = format!("encoder.model.encoder.layer.{l}");
    let att = format!("{b}.attention.attention");
    let mut qkv_w = Vec::new();
    let mut qkv_b = Vec::new();
    for n in ["query", "key", "value"] {
        qkv_w.extend_from_slice(&w.f32(&format!("{att}.{n}.weight"))?);
        qkv_b.extend_from_slice(&w.f32(&format!("{att}.{n}.bias"))?);
    }
    let h = cfg.vit_hidden;
    Ok(VitLayer {
        ada: Linear::load(w, &format!("{b}.adaLN_modulation.1"), true)?,
        ln_before: Norm::load(w, &format!("{b}.layernorm_before"), eps)?,
        qkv: Linear::from_parts(&att, qkv_w, &[3 * h, h], Some(qkv_b))?,
        attn_out: Linear::load(w, &format!("{b}.attention.output.dense"), true)?,
        ln_after: Norm::load(w, &format!("{b}.layernorm_after"), eps)?,
        fc1: Linear::load(w, &format!("{b}.intermediate.dense"), true)?,
        fc2: Linear::load(w, &format!("{b}.output.dense"), true)?,
    })
}

/// The encoder without its layers (`layers` empty): embeddings, camera embedder and final norm.
pub(crate) fn load_encoder_base(w: &Weights, cfg: &ModelConfig) -> Result<Encoder> {
    let e = "encoder.model";
    Ok(Encoder {
        cls: owned(w, &format!("{e}.embeddings.cls_token"))?,
        pos: owned(w, &format!("{e}.embeddings.position_embeddings"))?,
        patch_w: owned(
            w,
            &format!("{e}.embeddings.patch_embeddings.projection.weight"),
        )?,
        patch_b: owned(
            w,
            &format!("{e}.embeddings.patch_embeddings.projection.bias"),
        )?,
        cam0: Linear::load(w, "encoder.camera_embedder.0", true)?,
        cam2: Linear::load(w, "encoder.camera_embedder.2", true)?,
        layers: Vec::with_capacity(cfg.vit_layers),
        final_norm: Norm::load(w, &format!("{e}.layernorm"), cfg.vit_layer_norm_eps)?,
    })
}

/// Loads the transformer, taking every LoRA-adapted weight from `merged(key)`.
pub(crate) fn load_transformer(
    w: &Weights,
    cfg: &ModelConfig,
    merged: &dyn Fn(&str) -> Result<Vec<f32>>,
) -> Result<Transformer> {
    let mut t = load_transformer_base(w, cfg)?;
    for l in 0..cfg.transformer_layers {
        t.blocks.push(load_block(w, cfg, l, merged)?);
    }
    Ok(t)
}

/// Transformer block `l`, taking every LoRA-adapted weight from `merged(key)`.
pub(crate) fn load_block(
    w: &Weights,
    cfg: &ModelConfig,
    l: usize,
    merged: &dyn Fn(&str) -> Result<Vec<f32>>,
) -> Result<Block> {
    let beps = cfg.transformer_block_ln_eps;
    let b = format!("transformer.layers.{l}");
    Ok(Block {
        norm1: Norm::load(w, &format!("{b}.norm1"), beps)?,
        norm2: Norm::load(w, &format!("{b}.norm2"), beps)?,
        norm3: Norm::load(w, &format!("{b}.norm3"), beps)?,
        mlp0: Linear::load(w, &format!("{b}.mlp.0"), true)?,
        mlp3: Linear::load(w, &format!("{b}.mlp.3"), true)?,
        attn: load_attn(cfg, l, merged)?,
    })
}

/// The LoRA-adapted projections of block `l`, each taken from `merged(key)`.
pub(crate) fn load_attn(
    cfg: &ModelConfig,
    l: usize,
    merged: &dyn Fn(&str) -> Result<Vec<f32>>,
) -> Result<Attn> {
    let (e, dc) = (cfg.transformer_dim, cfg.transformer_cond_dim);
    let lin = |key: &str, shape: &[usize]| Linear::from_parts(key, merged(key)?, shape, None);
    let b = format!("transformer.layers.{l}");
    let x = format!("{b}.cross_attn");
    let s = format!("{b}.self_attn");
    let mut kv = merged(&format!("{x}.k_proj_weight"))?;
    kv.extend_from_slice(&merged(&format!("{x}.v_proj_weight"))?);
    Ok(Attn {
        cross_q: lin(&format!("{x}.q_proj_weight"), &[e, e])?,
        cross_kv: Linear::from_parts(&x, kv, &[2 * e, dc], None)?,
        cross_out: lin(&format!("{x}.out_proj.weight"), &[e, e])?,
        self_qkv: lin(&format!("{s}.in_proj_weight"), &[3 * e, e])?,
        self_out: lin(&format!("{s}.out_proj.weight"), &[e, e])?,
    })
}

/// The transformer without its blocks (`blocks` empty): position embedding, final norm, deconvolution.
pub(crate) fn load_transformer_base(w: &Weights, cfg: &ModelConfig) -> Result<Transformer> {
    Ok(Transformer {
        pos_embed: owned(w, "transformer.pos_embed")?,
        blocks: Vec::with_capacity(cfg.transformer_layers),
        norm: Norm::load(w, "transformer.norm", cfg.transformer_final_ln_eps)?,
        deconv_w: owned(w, "transformer.deconv.weight")?,
        deconv_b: owned(w, "transformer.deconv.bias")?,
    })
}

/// Base weight `key` of `base` with the LoRA factors of `adapter` (for LoRA targets; others unchanged).
pub(crate) fn adapter_merged(
    base: &Weights,
    adapter: &Weights,
    key: &str,
    scale: f64,
) -> Result<Vec<f32>> {
    let w = base.f32(key)?;
    let Some(t) = base
        .config()
        .lora_targets()
        .into_iter()
        .find(|t| t.base == key)
    else {
        return Ok(w.into_owned());
    };
    let ctx = |e: Error| Error::WeightMismatch(format!("adapter: {}", e.message()));
    merge_lora(
        key,
        &w,
        base.shape(key)?,
        &adapter.f32(&t.a).map_err(ctx)?,
        adapter.shape(&t.a).map_err(ctx)?,
        &adapter.f32(&t.b).map_err(ctx)?,
        adapter.shape(&t.b).map_err(ctx)?,
        scale,
    )
}
