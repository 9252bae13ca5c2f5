//! The CLIP text encoder (transformers 4.42 `CLIPTextModel`) on the GPU: the prompt encoder of the
//! canonicalisation pipeline, whose `last_hidden_state` is the reference UNet's `encoder_hidden_states`.
//!
//! As transformers computes it: `x = token_embedding[ids] + position_embedding[0..L]` (gathered on the host,
//! one f32 add per element as torch does); then per encoder layer, exactly the vision tower's pre-LN layer
//! ([`clip`](super::clip)) with a causal mask (query i attends to keys 0..=i); `last_hidden_state =
//! final_layer_norm(x)` (transformers applies it inside `CLIPTextTransformer`, so `text_encoder(ids)[0]` is
//! normed). The pipelines pass no attention mask, so padding tokens are attended to like any other (the
//! causal mask alone decides). Every LayerNorm uses `layer_norm_eps`.
//!
//! Weights come from the component folder (`config.json` + `model.safetensors`, the original keys); every key
//! and shape is checked against the layout the config implies before anything is uploaded. The
//! `text_model.embeddings.position_ids` buffer some checkpoints carry is accepted with its shape `[1, P]`.

use super::clip::{
    component_dir, encoder_layout, open_checked, read_config, ClipLayer, ConfigFields,
    LayerScratch, Reader,
};
use super::tokenizer::Tokenizer;
use crate::error::{Error, Result};
use crate::gpu::{Budget, DType, Gpu, Tensor};
use crate::kernels::cpu::attention::AttnMask;
use crate::kernels::Act;
pub use crate::nn::device::ForwardStats;
use crate::nn::device::{DevNorm, Run};
use crate::nn::trace::Trace;
use std::path::Path;

/// GPU time of the text encoder is reported under this stage name.
pub const STAGE: &str = "clip_text";
/// The optional position-id buffer of some checkpoints (not a parameter).
pub const POSITION_IDS_KEY: &str = "text_model.embeddings.position_ids";
/// Name of the tensor in an embeddings file written by [`write_text_embeds`].
pub const TEXT_EMBEDS_KEY: &str = "text_embeddings";

/// The `CLIPTextConfig` fields that shape the network (`text_encoder/config.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct ClipTextConfig {
    /// Rows of the token embedding table.
    pub vocab_size: usize,
    /// Token width.
    pub hidden_size: usize,
    /// MLP hidden width.
    pub intermediate_size: usize,
    /// Encoder layers.
    pub num_hidden_layers: usize,
    /// Attention heads per layer.
    pub num_attention_heads: usize,
    /// Rows of the position embedding table: the longest sequence.
    pub max_position_embeddings: usize,
    /// Epsilon of every LayerNorm.
    pub layer_norm_eps: f32,
    /// The MLP activation (`hidden_act`).
    pub act: Act,
}

impl ClipTextConfig {
    /// Parses a transformers `CLIPTextConfig` as a `text_encoder/` folder stores it (`model_type`
    /// `clip_text_model`; absent sizes take transformers' defaults); `shown` names the file in errors.
    pub fn from_json(text: &str, shown: &str) -> Result<ClipTextConfig> {
        let f = ConfigFields::parse(text, shown, "clip_text_model", "CLIPTextConfig")?;
        // transformers' CLIPTextConfig defaults where a key is absent.
        let c = ClipTextConfig {
            vocab_size: f.uint("vocab_size", 49408)?,
            hidden_size: f.uint("hidden_size", 512)?,
            intermediate_size: f.uint("intermediate_size", 2048)?,
            num_hidden_layers: f.uint("num_hidden_layers", 12)?,
            num_attention_heads: f.uint("num_attention_heads", 8)?,
            max_position_embeddings: f.uint("max_position_embeddings", 77)?,
            layer_norm_eps: f.eps()?,
            act: f.act()?,
        };
        f.check_heads(c.hidden_size, c.num_attention_heads)?;
        Ok(c)
    }

    /// Reads `<dir>/config.json`.
    pub fn from_dir(dir: &Path) -> Result<ClipTextConfig> {
        let (text, shown) = read_config(dir)?;
        ClipTextConfig::from_json(&text, &shown)
    }

    /// Channels per head.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads
    }

    /// Every parameter of the transformers state dict of this config, with its shape.
    pub fn expected_layout(&self) -> Vec<(String, Vec<usize>)> {
        let (d, m) = (self.hidden_size, self.intermediate_size);
        let e = "text_model.embeddings";
        let mut l = vec![
            (
                format!("{e}.token_embedding.weight"),
                vec![self.vocab_size, d],
            ),
            (
                format!("{e}.position_embedding.weight"),
                vec![self.max_position_embeddings, d],
            ),
        ];
        for s in ["weight", "bias"] {
            l.push((format!("text_model.final_layer_norm.{s}"), vec![d]));
        }
        l.extend(encoder_layout("text_model", self.num_hidden_layers, d, m));
        l
    }
}

/// The CLIP text encoder, weights on the device (the embedding tables on the host, for the gather).
pub struct ClipText {
    gpu: Gpu,
    cfg: ClipTextConfig,
    tok: Vec<f32>,
    pos: Vec<f32>,
    layers: Vec<ClipLayer>,
    final_ln: DevNorm,
}

impl ClipText {
    /// Loads a `text_encoder/` folder (`config.json`, `model.safetensors`): the config is parsed, every key
    /// and shape checked (missing, unexpected and mis-shaped tensors are named; `position_ids` is allowed
    /// only as the `[1, max_position_embeddings]` buffer), then the weights uploaded.
    pub fn load(gpu: &Gpu, dir: &Path) -> Result<ClipText> {
        component_dir(dir, "text encoder")?;
        let cfg = ClipTextConfig::from_dir(dir)?;
        // The position-id buffer is checked like a parameter, so a mis-shaped one is named; never read.
        let buffer = [(
            POSITION_IDS_KEY.to_string(),
            vec![1, cfg.max_position_embeddings],
        )];
        let file = open_checked(dir, "text encoder", cfg.expected_layout(), &buffer)?;
        let r = Reader { file: &file };
        let b = Budget::new(u64::MAX);
        let (d, m, eps) = (cfg.hidden_size, cfg.intermediate_size, cfg.layer_norm_eps);
        let e = "text_model.embeddings";
        let tok = r.vec(&format!("{e}.token_embedding.weight"))?;
        let pos = r.vec(&format!("{e}.position_embedding.weight"))?;
        let final_ln = DevNorm::upload(
            gpu,
            &b,
            "clip_text final_layer_norm",
            &r.norm("text_model.final_layer_norm", eps)?,
        )?;
        let mut layers = Vec::with_capacity(cfg.num_hidden_layers);
        for i in 0..cfg.num_hidden_layers {
            let k = format!("text_model.encoder.layers.{i}");
            let label = format!("clip_text layer {i}");
            layers.push(ClipLayer::upload(
                gpu,
                &b,
                &r,
                &k,
                &label,
                d,
                m,
                eps,
                // Run once per prompt and freed: f32 whatever the file stores.
                DType::F32,
            )?);
        }
        Ok(ClipText {
            gpu: gpu.clone(),
            cfg,
            tok,
            pos,
            layers,
            final_ln,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ClipTextConfig {
        &self.cfg
    }

    /// `last_hidden_state` `[n, L, hidden_size]` of `n` sequences of `L = ids.len() / n` token ids
    /// (1 <= L <= `max_position_embeddings`; 77 for the pipelines). An id past the vocabulary, or a length
    /// that does not split into `n` rows, is a named error. With `trace`, records `clip_text_embeddings`,
    /// `clip_text_layer{i}_out` and `clip_text_last_hidden_state` (`[n, L, D]`).
    pub fn forward<I>(&self, ids: &[I], n: usize, trace: Option<&mut Trace>) -> Result<Vec<f32>>
    where
        I: Copy + TryInto<usize> + std::fmt::Display,
    {
        self.forward_timed(ids, n, trace, &mut ForwardStats::default())
    }

    /// [`ClipText::forward`], adding the GPU time per kernel to `stats` (stage [`STAGE`]).
    pub fn forward_timed<I>(
        &self,
        ids: &[I],
        n: usize,
        trace: Option<&mut Trace>,
        stats: &mut ForwardStats,
    ) -> Result<Vec<f32>>
    where
        I: Copy + TryInto<usize> + std::fmt::Display,
    {
        let c = &self.cfg;
        let (d, p) = (c.hidden_size, c.max_position_embeddings);
        if n == 0 || ids.is_empty() || ids.len() % n != 0 || ids.len() / n > p {
            return Err(Error::invalid(format!(
                "CLIP text input: {} ids for {n} sequence(s); expected n >= 1 rows of 1..={p} ids",
                ids.len()
            )));
        }
        let t = ids.len() / n;
        let mut x0 = vec![0f32; ids.len() * d];
        for (r, &id) in ids.iter().enumerate() {
            let row = id
                .try_into()
                .ok()
                .filter(|&i| i < c.vocab_size)
                .ok_or_else(|| {
                    Error::invalid(format!(
                        "CLIP text input: token id {id} (sequence {}, position {}) is outside the vocabulary of {}",
                        r / t,
                        r % t,
                        c.vocab_size
                    ))
                })?;
            let j = r % t;
            let (te, pe) = (&self.tok[row * d..][..d], &self.pos[j * d..][..d]);
            for ((o, a), b) in x0[r * d..][..d].iter_mut().zip(te).zip(pe) {
                *o = a + b;
            }
        }
        let mut progress = |_: f32| true;
        let mut run = Run {
            trace,
            progress: &mut progress,
            stats,
            done: 0.0,
            steps: 1.0,
        };
        let gpu = &self.gpu;
        let b = Budget::new(u64::MAX);
        let rows = n * t;
        let x = Tensor::from_slice(gpu, &b, "clip_text hidden", &[rows, d], &x0)?;
        let out = Tensor::new(gpu, &b, "clip_text last_hidden_state", &[rows, d])?;
        run.trace("clip_text_embeddings", &[n, t, d], &x)?;
        let scratch = LayerScratch::new(gpu, &b, "clip_text", rows, d, c.intermediate_size)?;
        let heads = c.num_attention_heads;
        for (i, l) in self.layers.iter().enumerate() {
            let mut rec = gpu.record("clip_text layer");
            l.record(&mut rec, &x, &scratch, n, t, heads, c.act, AttnMask::Causal)?;
            run.submit(STAGE, rec)?;
            run.trace(&format!("clip_text_layer{i}_out"), &[n, t, d], &x)?;
        }
        let mut rec = gpu.record("clip_text final_layer_norm");
        self.final_ln.record(&mut rec, &x, None, &out)?;
        run.submit(STAGE, rec)?;
        run.trace("clip_text_last_hidden_state", &[n, t, d], &out)?;
        out.to_vec()
    }

    /// Tokenizes `prompts` with `tok` (each padded to its `model_max_length`) and encodes them:
    /// `last_hidden_state` `[prompts.len(), L, hidden_size]`, prompt-major. A tokenizer whose ids or length
    /// do not fit this encoder is a named error.
    pub fn encode_prompts(&self, tok: &Tokenizer, prompts: &[&str]) -> Result<Vec<f32>> {
        if prompts.is_empty() {
            return Err(Error::invalid("CLIP text: no prompts to encode"));
        }
        if tok.max_len() > self.cfg.max_position_embeddings {
            return Err(Error::invalid(format!(
                "CLIP text: the tokenizer pads to {} tokens; the encoder has {} positions",
                tok.max_len(),
                self.cfg.max_position_embeddings
            )));
        }
        let ids: Vec<u32> = prompts.iter().flat_map(|p| tok.encode(p)).collect();
        self.forward(&ids, prompts.len(), None)
    }
}

/// Writes `text_embeddings [n, l, d]` as a safetensors file (one float32 tensor [`TEXT_EMBEDS_KEY`]),
/// atomically.
pub fn write_text_embeds(path: &Path, embeds: &[f32], shape: [usize; 3]) -> Result<()> {
    use safetensors::tensor::{Dtype, TensorView};
    let what = format!("text_embeddings {shape:?}");
    if embeds.len() != shape.iter().product::<usize>() {
        return Err(Error::internal(format!(
            "{what} with {} values",
            embeds.len()
        )));
    }
    let view = TensorView::new(Dtype::F32, shape.to_vec(), bytemuck::cast_slice(embeds))
        .map_err(|e| Error::internal(format!("{what}: {e}")))?;
    let bytes = safetensors::serialize([(TEXT_EMBEDS_KEY, view)], None)
        .map_err(|e| Error::internal(format!("{what}: {e}")))?;
    crate::io::write_atomic(path, &bytes)
}
