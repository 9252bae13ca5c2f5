//! The CLIP vision tower with projection (transformers 4.42 `CLIPVisionModelWithProjection`) on the GPU:
//! the image encoder of both diffusion pipelines, whose `image_embeds` condition the UNets.
//!
//! As transformers computes it: a patch convolution without bias (kernel = stride = `patch_size`) gives the
//! grid tokens, row-major; the class embedding goes in front and the position embedding is added;
//! `pre_layrnorm`; then per encoder layer `x += out_proj(attn(layer_norm1 x))` (q/k/v/out with biases,
//! softmax scale `head_dim^-0.5`) and `x += fc2(act(fc1(layer_norm2 x)))` with the config's `hidden_act`
//! (`gelu` = exact erf GELU as the ViT-H config has, or `quick_gelu`); `last_hidden_state` is the encoder
//! output (not normed); `pooled = post_layernorm(x[:, 0])`; `image_embeds = visual_projection(pooled)`
//! (no bias). Every LayerNorm uses `layer_norm_eps`.
//!
//! Weights come from the component folder (`config.json` + `model.safetensors`, the original keys); every key
//! and shape is checked against the layout the config implies before anything is uploaded. They are stored
//! as f32, or with [`ClipVision::load_with`] and [`WeightPrecision::F16`] the patch conv and Linear weights
//! as f16 (half the device memory, sums still f32; ~5e-4 relative from the f32 result on the golden cases).

use crate::error::{Error, Result};
use crate::gpu::{Budget, DType, Gpu, Recorder, Tensor};
use crate::kernels::add::add;
use crate::kernels::attention::{record_attention, MAX_HEAD_DIM};
use crate::kernels::conv2d::{conv2d, Conv2dShape};
use crate::kernels::cpu::attention::{AttnMask, AttnShape};
use crate::kernels::Act;
pub use crate::nn::device::ForwardStats;
pub use crate::nn::device::WeightPrecision;
use crate::nn::device::{upload_weight, DevLinear, DevNorm, Run};
use crate::nn::load::{Linear, Norm};
use crate::nn::trace::Trace;
use crate::nn::weights::{check_layout_lists, TensorFile};
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;

/// GPU time of the image encoder is reported under this stage name.
pub const STAGE: &str = "clip";
/// The weights file inside a transformers component folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";

/// The `CLIPVisionConfig` fields that shape the network (`image_encoder/config.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct ClipConfig {
    /// Token width.
    pub hidden_size: usize,
    /// MLP hidden width.
    pub intermediate_size: usize,
    /// Encoder layers.
    pub num_hidden_layers: usize,
    /// Attention heads per layer.
    pub num_attention_heads: usize,
    /// Input image side.
    pub image_size: usize,
    /// Patch side (kernel and stride of the patch convolution).
    pub patch_size: usize,
    /// Image channels.
    pub num_channels: usize,
    /// Width of `image_embeds`.
    pub projection_dim: usize,
    /// Epsilon of every LayerNorm.
    pub layer_norm_eps: f32,
    /// The MLP activation (`hidden_act`).
    pub act: Act,
}

impl ClipConfig {
    /// Parses a transformers `CLIPVisionConfig` as an `image_encoder/` folder stores it (`model_type`
    /// `clip_vision_model`; absent sizes take transformers' defaults); `shown` names the file in errors.
    pub fn from_json(text: &str, shown: &str) -> Result<ClipConfig> {
        let f = ConfigFields::parse(text, shown, "clip_vision_model", "CLIPVisionConfig")?;
        // transformers' CLIPVisionConfig defaults (ViT-B/32) where a key is absent.
        let uint = |key: &str, default: usize| f.uint(key, default);
        let (act, layer_norm_eps) = (f.act()?, f.eps()?);
        let c = ClipConfig {
            hidden_size: uint("hidden_size", 768)?,
            intermediate_size: uint("intermediate_size", 3072)?,
            num_hidden_layers: uint("num_hidden_layers", 12)?,
            num_attention_heads: uint("num_attention_heads", 12)?,
            image_size: uint("image_size", 224)?,
            patch_size: uint("patch_size", 32)?,
            num_channels: uint("num_channels", 3)?,
            projection_dim: uint("projection_dim", 512)?,
            layer_norm_eps,
            act,
        };
        f.check_heads(c.hidden_size, c.num_attention_heads)?;
        if c.patch_size > c.image_size {
            return Err(f.bad(
                "patch_size",
                &format!("larger than image_size {}", c.image_size),
            ));
        }
        Ok(c)
    }

    /// Reads `<dir>/config.json`.
    pub fn from_dir(dir: &Path) -> Result<ClipConfig> {
        let (text, shown) = read_config(dir)?;
        ClipConfig::from_json(&text, &shown)
    }

    /// Channels per head.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads
    }

    /// Patches per side.
    pub fn grid(&self) -> usize {
        self.image_size / self.patch_size
    }

    /// Tokens per image (class token + patches).
    pub fn tokens(&self) -> usize {
        1 + self.grid() * self.grid()
    }

    /// Every tensor of the transformers state dict of this config, with its shape.
    pub fn expected_layout(&self) -> Vec<(String, Vec<usize>)> {
        let (d, m, p) = (self.hidden_size, self.intermediate_size, self.patch_size);
        let e = "vision_model.embeddings";
        let mut l = vec![
            (format!("{e}.class_embedding"), vec![d]),
            (
                format!("{e}.patch_embedding.weight"),
                vec![d, self.num_channels, p, p],
            ),
            (
                format!("{e}.position_embedding.weight"),
                vec![self.tokens(), d],
            ),
            (
                "visual_projection.weight".into(),
                vec![self.projection_dim, d],
            ),
        ];
        for n in ["pre_layrnorm", "post_layernorm"] {
            for s in ["weight", "bias"] {
                l.push((format!("vision_model.{n}.{s}"), vec![d]));
            }
        }
        l.extend(encoder_layout("vision_model", self.num_hidden_layers, d, m));
        l
    }
}

/// Refuses a `dir` that is not a folder; `what` names the component.
pub(crate) fn component_dir(dir: &Path, what: &str) -> Result<()> {
    if dir.is_dir() {
        return Ok(());
    }
    Err(Error::invalid(format!(
        "{what} folder {} does not exist or is not a folder",
        dir.display()
    )))
}

/// Maps `<dir>/`[`WEIGHTS_FILE`] and checks every key and shape against `want` (missing, unexpected and
/// mis-shaped tensors are named); each `optional` entry is expected only when its key is in the file (a
/// buffer some checkpoints carry), and then with its shape.
pub(crate) fn open_checked(
    dir: &Path,
    what: &str,
    mut want: Vec<(String, Vec<usize>)>,
    optional: &[(String, Vec<usize>)],
) -> Result<TensorFile> {
    let path = dir.join(WEIGHTS_FILE);
    if !path.is_file() {
        return Err(Error::invalid(format!(
            "{what} folder {}: no {WEIGHTS_FILE}",
            dir.display()
        )));
    }
    let file = TensorFile::open(&path)?;
    let have: Vec<(String, Vec<usize>)> = file.layout().into_iter().collect();
    want.extend(
        optional
            .iter()
            .filter(|(k, _)| have.iter().any(|(h, _)| h == k))
            .cloned(),
    );
    check_layout_lists(&want, &have)
        .map_err(|e| Error::WeightMismatch(format!("{}: {}", path.display(), e.message())))?;
    Ok(file)
}

/// Reads `<dir>/config.json`, giving its text and its path for messages.
pub(crate) fn read_config(dir: &Path) -> Result<(String, String)> {
    let path = dir.join("config.json");
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&shown, e))?;
    Ok((text, shown))
}

/// The fields the CLIP vision and text configs share, read with named errors (`shown` names the file).
pub(crate) struct ConfigFields {
    pub(crate) v: Value,
    pub(crate) shown: String,
}

impl ConfigFields {
    /// Parses `text` and checks `model_type` (transformers writes it into every saved config; without it this
    /// is some other folder); `class` names the transformers config class in the message.
    pub(crate) fn parse(text: &str, shown: &str, model_type: &str, class: &str) -> Result<Self> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| Error::format(format!("{shown}: not valid JSON: {e}")))?;
        let f = ConfigFields {
            v,
            shown: shown.to_string(),
        };
        if f.v.get("model_type").and_then(Value::as_str) != Some(model_type) {
            return Err(f.bad(
                "model_type",
                &format!("expected {model_type} (a transformers {class})"),
            ));
        }
        Ok(f)
    }

    /// A format error naming the file, the key and its value.
    pub(crate) fn bad(&self, key: &str, what: &str) -> Error {
        Error::format(format!(
            "{}: {key} = {}: {what}",
            self.shown,
            self.v.get(key).unwrap_or(&Value::Null)
        ))
    }

    /// A positive integer up to 65536, `default` when absent.
    pub(crate) fn uint(&self, key: &str, default: usize) -> Result<usize> {
        match self.v.get(key) {
            None | Some(Value::Null) => Ok(default),
            Some(x) => match x.as_u64() {
                Some(n) if n > 0 && n <= 1 << 16 => Ok(n as usize),
                _ => Err(self.bad(key, "expected a positive integer up to 65536")),
            },
        }
    }

    /// `hidden_act`: `quick_gelu` (transformers' default for CLIP) or exact `gelu`.
    pub(crate) fn act(&self) -> Result<Act> {
        match self.v.get("hidden_act").map(|a| a.as_str()) {
            None | Some(Some("quick_gelu")) => Ok(Act::QuickGelu),
            Some(Some("gelu")) => Ok(Act::Gelu),
            Some(_) => Err(self.bad("hidden_act", "only gelu and quick_gelu are supported")),
        }
    }

    /// `layer_norm_eps`, 1e-5 when absent.
    pub(crate) fn eps(&self) -> Result<f32> {
        match self.v.get("layer_norm_eps") {
            None | Some(Value::Null) => Ok(1e-5),
            Some(x) => match x.as_f64() {
                Some(f) if f.is_finite() && f > 0.0 && f < 1.0 => Ok(f as f32),
                _ => Err(self.bad("layer_norm_eps", "expected a number in (0, 1)")),
            },
        }
    }

    /// The heads must divide the width into heads the attention kernel can run.
    pub(crate) fn check_heads(&self, hidden: usize, heads: usize) -> Result<()> {
        if hidden % heads != 0 {
            return Err(self.bad(
                "num_attention_heads",
                &format!("does not divide hidden_size {hidden}"),
            ));
        }
        if hidden / heads > MAX_HEAD_DIM {
            return Err(self.bad(
                "num_attention_heads",
                &format!(
                    "gives head_dim {} past the attention kernel's {MAX_HEAD_DIM}",
                    hidden / heads
                ),
            ));
        }
        Ok(())
    }
}

/// Every tensor of the `layers` CLIP encoder layers under `<model>.encoder.layers.<i>`, width `d`, MLP `m`.
pub(crate) fn encoder_layout(
    model: &str,
    layers: usize,
    d: usize,
    m: usize,
) -> Vec<(String, Vec<usize>)> {
    let mut l = Vec::new();
    for i in 0..layers {
        let k = format!("{model}.encoder.layers.{i}");
        for n in ["layer_norm1", "layer_norm2"] {
            for s in ["weight", "bias"] {
                l.push((format!("{k}.{n}.{s}"), vec![d]));
            }
        }
        for n in ["q_proj", "k_proj", "v_proj", "out_proj"] {
            l.push((format!("{k}.self_attn.{n}.weight"), vec![d, d]));
            l.push((format!("{k}.self_attn.{n}.bias"), vec![d]));
        }
        l.push((format!("{k}.mlp.fc1.weight"), vec![m, d]));
        l.push((format!("{k}.mlp.fc1.bias"), vec![m]));
        l.push((format!("{k}.mlp.fc2.weight"), vec![d, m]));
        l.push((format!("{k}.mlp.fc2.bias"), vec![d]));
    }
    l
}

/// The outputs of one forward pass, `n` images.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipOutput {
    /// `image_embeds` `[n, projection_dim]`.
    pub image_embeds: Vec<f32>,
    /// `post_layernorm(last_hidden_state[:, 0])` `[n, hidden_size]`.
    pub pooled: Vec<f32>,
}

/// One pre-LN CLIP encoder layer on the device (shared by the vision and text towers).
pub(crate) struct ClipLayer {
    ln1: DevNorm,
    qkv: DevLinear,
    out: DevLinear,
    ln2: DevNorm,
    fc1: DevLinear,
    fc2: DevLinear,
}

/// Work tensors of [`ClipLayer::record`] for `rows` tokens, allocated once per forward pass.
pub(crate) struct LayerScratch {
    ln: Tensor,
    qkv: Tensor,
    att: Tensor,
    ao: Tensor,
    mh: Tensor,
}

impl LayerScratch {
    /// Tensors for `rows` tokens of width `d` and MLP width `m`; `label` prefixes their debug names.
    pub(crate) fn new(
        gpu: &Gpu,
        b: &Arc<Budget>,
        label: &str,
        rows: usize,
        d: usize,
        m: usize,
    ) -> Result<LayerScratch> {
        let ten =
            |name: &str, shape: &[usize]| Tensor::new(gpu, b, &format!("{label} {name}"), shape);
        Ok(LayerScratch {
            ln: ten("ln", &[rows, d])?,
            qkv: ten("qkv", &[rows, 3 * d])?,
            att: ten("attention", &[rows, d])?,
            ao: ten("attention out", &[rows, d])?,
            mh: ten("mlp hidden", &[rows, m])?,
        })
    }
}

impl ClipLayer {
    /// Uploads layer `<key>` (`...encoder.layers.<i>`, already layout-checked) of width `d`, MLP `m`;
    /// q, k and v are packed into one `[3D, D]` projection. `label` prefixes the debug names.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn upload(
        gpu: &Gpu,
        b: &Arc<Budget>,
        r: &Reader<'_>,
        key: &str,
        label: &str,
        d: usize,
        m: usize,
        eps: f32,
        dtype: DType,
    ) -> Result<ClipLayer> {
        let k = key;
        let n = |s: &str| format!("{label} {s}");
        let (mut w, mut bias) = (Vec::with_capacity(3 * d * d), Vec::with_capacity(3 * d));
        for pr in ["q_proj", "k_proj", "v_proj"] {
            w.extend(r.vec(&format!("{k}.self_attn.{pr}.weight"))?);
            bias.extend(r.vec(&format!("{k}.self_attn.{pr}.bias"))?);
        }
        let qkv = Linear {
            w,
            b: Some(bias),
            inp: d,
            out: 3 * d,
        };
        Ok(ClipLayer {
            ln1: DevNorm::upload(
                gpu,
                b,
                &n("layer_norm1"),
                &r.norm(&format!("{k}.layer_norm1"), eps)?,
            )?,
            qkv: DevLinear::upload_with(gpu, b, &n("qkv"), &qkv, dtype)?,
            out: DevLinear::upload_with(
                gpu,
                b,
                &n("out_proj"),
                &r.linear(&format!("{k}.self_attn.out_proj"), d, d, true)?,
                dtype,
            )?,
            ln2: DevNorm::upload(
                gpu,
                b,
                &n("layer_norm2"),
                &r.norm(&format!("{k}.layer_norm2"), eps)?,
            )?,
            fc1: DevLinear::upload_with(
                gpu,
                b,
                &n("fc1"),
                &r.linear(&format!("{k}.mlp.fc1"), m, d, true)?,
                dtype,
            )?,
            fc2: DevLinear::upload_with(
                gpu,
                b,
                &n("fc2"),
                &r.linear(&format!("{k}.mlp.fc2"), d, m, true)?,
                dtype,
            )?,
        })
    }

    /// Records `x += out_proj(attn(layer_norm1 x))`, `x += fc2(act(fc1(layer_norm2 x)))` on the residual
    /// stream `x` `[n*t, d]` (n sequences of t tokens), with `heads` heads and the given mask.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        x: &'a Tensor,
        s: &'a LayerScratch,
        n: usize,
        t: usize,
        heads: usize,
        act: Act,
        mask: AttnMask,
    ) -> Result<()> {
        let d = self.out.out;
        self.ln1.record(rec, x, None, &s.ln)?;
        self.qkv.record(rec, &s.ln, Act::None, &s.qkv)?;
        let shape = AttnShape {
            batch: n,
            heads,
            lq: t,
            lk: t,
            head_dim: d / heads,
            q_stride: 3 * d,
            kv_stride: 3 * d,
            mask,
        };
        record_attention(rec, &s.qkv, &s.qkv, &s.qkv, &shape, 0, d, 2 * d, &s.att)?;
        self.out.record(rec, &s.att, Act::None, &s.ao)?;
        add(rec, x, &s.ao, x)?;
        self.ln2.record(rec, x, None, &s.ln)?;
        self.fc1.record(rec, &s.ln, act, &s.mh)?;
        self.fc2.record(rec, &s.mh, Act::None, &s.ao)?;
        add(rec, x, &s.ao, x)
    }
}

/// The CLIP vision tower with projection, weights on the device.
pub struct ClipVision {
    gpu: Gpu,
    cfg: ClipConfig,
    patch_w: Tensor,
    cls: Tensor,
    pos: Tensor,
    pre: DevNorm,
    layers: Vec<ClipLayer>,
    post: DevNorm,
    proj: DevLinear,
    weights: Arc<Budget>,
}

/// Reads tensors by key from the checked file, refusing non-finite values by name.
pub(crate) struct Reader<'f> {
    pub(crate) file: &'f TensorFile,
}

impl Reader<'_> {
    /// Tensor `key` as f32, every value finite.
    pub(crate) fn vec(&self, key: &str) -> Result<Vec<f32>> {
        let data = self.file.f32(key)?;
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::WeightMismatch(format!(
                "{}: tensor {key} holds {} at index {i}",
                self.file.path(),
                data[i]
            )));
        }
        Ok(data.into_owned())
    }

    /// `<key>.weight` `[out, inp]` and, with `bias`, `<key>.bias`.
    pub(crate) fn linear(&self, key: &str, out: usize, inp: usize, bias: bool) -> Result<Linear> {
        Ok(Linear {
            w: self.vec(&format!("{key}.weight"))?,
            b: if bias {
                Some(self.vec(&format!("{key}.bias"))?)
            } else {
                None
            },
            inp,
            out,
        })
    }

    /// LayerNorm `<key>.weight` / `<key>.bias` with `eps`.
    pub(crate) fn norm(&self, key: &str, eps: f32) -> Result<Norm> {
        Ok(Norm {
            gamma: self.vec(&format!("{key}.weight"))?,
            beta: self.vec(&format!("{key}.bias"))?,
            eps,
        })
    }
}

impl ClipVision {
    /// Loads an `image_encoder/` folder (`config.json`, `model.safetensors`): the config is parsed, every key
    /// and shape checked (missing, unexpected and mis-shaped tensors are named), then the weights uploaded
    /// as the file stores them ([`WeightPrecision::Stored`]; q, k and v packed into one `[3D, D]`
    /// projection).
    pub fn load(gpu: &Gpu, dir: &Path) -> Result<ClipVision> {
        ClipVision::load_with(gpu, dir, WeightPrecision::Stored)
    }

    /// [`ClipVision::load`] with the patch convolution and every Linear weight (q|k|v, out, fc1, fc2, the
    /// projection) stored in `precision`; biases, LayerNorms, the class and position embeddings stay f32.
    pub fn load_with(gpu: &Gpu, dir: &Path, precision: WeightPrecision) -> Result<ClipVision> {
        component_dir(dir, "image encoder")?;
        let cfg = ClipConfig::from_dir(dir)?;
        let file = open_checked(dir, "image encoder", cfg.expected_layout(), &[])?;
        let r = Reader { file: &file };
        let dtype = precision.resolve(&file);
        let b = Budget::new(u64::MAX);
        let (d, m, p, eps) = (
            cfg.hidden_size,
            cfg.intermediate_size,
            cfg.patch_size,
            cfg.layer_norm_eps,
        );
        let up = |name: &str, shape: &[usize], data: &[f32]| {
            Tensor::from_slice(gpu, &b, name, shape, data)
        };
        let e = "vision_model.embeddings";
        let patch_w = upload_weight(
            dtype,
            gpu,
            &b,
            "clip patch w",
            &[d, cfg.num_channels, p, p],
            &r.vec(&format!("{e}.patch_embedding.weight"))?,
        )?;
        let cls = up("clip class", &[d], &r.vec(&format!("{e}.class_embedding"))?)?;
        let pos = up(
            "clip pos",
            &[cfg.tokens(), d],
            &r.vec(&format!("{e}.position_embedding.weight"))?,
        )?;
        let pre = DevNorm::upload(
            gpu,
            &b,
            "clip pre_layrnorm",
            &r.norm("vision_model.pre_layrnorm", eps)?,
        )?;
        let post = DevNorm::upload(
            gpu,
            &b,
            "clip post_layernorm",
            &r.norm("vision_model.post_layernorm", eps)?,
        )?;
        let proj = DevLinear::upload_with(
            gpu,
            &b,
            "clip visual_projection",
            &r.linear("visual_projection", cfg.projection_dim, d, false)?,
            dtype,
        )?;
        let mut layers = Vec::with_capacity(cfg.num_hidden_layers);
        for i in 0..cfg.num_hidden_layers {
            let k = format!("vision_model.encoder.layers.{i}");
            let label = format!("clip layer {i}");
            layers.push(ClipLayer::upload(
                gpu, &b, &r, &k, &label, d, m, eps, dtype,
            )?);
        }
        Ok(ClipVision {
            gpu: gpu.clone(),
            cfg,
            patch_w,
            cls,
            pos,
            pre,
            layers,
            post,
            proj,
            weights: b,
        })
    }

    /// Device memory the weights occupy, in bytes.
    pub fn weight_bytes(&self) -> u64 {
        self.weights.used()
    }

    /// The configuration.
    pub fn config(&self) -> &ClipConfig {
        &self.cfg
    }

    /// Encodes `n` preprocessed images (`pixels` `[n, C, S, S]`, S = `image_size`, CLIP-normalised).
    /// With `trace`, records under the golden names and shapes (`clip_patch_embeds` `[n, D, g, g]`,
    /// `clip_embeddings`, `clip_pre_layrnorm`, `clip_layer{i}_out`, `clip_last_hidden_state`,
    /// `clip_pooled_post_layernorm`, `clip_image_embeds`).
    pub fn forward(
        &self,
        pixels: &[f32],
        n: usize,
        trace: Option<&mut Trace>,
    ) -> Result<ClipOutput> {
        self.forward_timed(pixels, n, trace, &mut ForwardStats::default())
    }

    /// [`ClipVision::forward`], adding the GPU time per kernel to `stats` (stage [`STAGE`]).
    pub fn forward_timed(
        &self,
        pixels: &[f32],
        n: usize,
        trace: Option<&mut Trace>,
        stats: &mut ForwardStats,
    ) -> Result<ClipOutput> {
        let c = &self.cfg;
        let (s, ch, d) = (c.image_size, c.num_channels, c.hidden_size);
        if n == 0 || pixels.len() != n * ch * s * s {
            return Err(Error::invalid(format!(
                "CLIP input: {} values for {n} image(s); expected n >= 1 and n*{ch}*{s}*{s}",
                pixels.len()
            )));
        }
        if let Some(i) = pixels.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(format!(
                "CLIP input: pixel value {} at index {i} is not finite",
                pixels[i]
            )));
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
        let b: Arc<Budget> = Budget::new(u64::MAX);
        let ten = |name: &str, shape: &[usize]| Tensor::new(gpu, &b, name, shape);
        let (g, t) = (c.grid(), c.tokens());
        let rows = n * t;
        let pix = Tensor::from_slice(gpu, &b, "clip pixels", &[n, ch, s, s], pixels)?;
        let patches = ten("clip patch tokens", &[n, g * g, d])?;
        let h = ten("clip embeddings", &[rows, d])?;
        let posn = ten("clip pos per image", &[rows, d])?;
        let x = ten("clip hidden", &[rows, d])?;
        {
            let mut rec = gpu.record("clip embed");
            let shape = Conv2dShape {
                n,
                cin: ch,
                h: s,
                w: s,
                cout: d,
                kh: c.patch_size,
                kw: c.patch_size,
                stride: c.patch_size,
                pad: [0; 4],
                in_nhwc: false,
                out_nhwc: true,
            };
            conv2d(&mut rec, &pix, &self.patch_w, None, None, &shape, &patches)?;
            let row = (d * 4) as u64;
            for i in 0..n as u64 {
                let at = i * t as u64 * row;
                rec.copy(&self.cls.buf, 0, &h.buf, at, row)?;
                rec.copy(
                    &patches.buf,
                    i * (g * g) as u64 * row,
                    &h.buf,
                    at + row,
                    (g * g) as u64 * row,
                )?;
                rec.copy(&self.pos.buf, 0, &posn.buf, at, t as u64 * row)?;
            }
            add(&mut rec, &h, &posn, &h)?;
            self.pre.record(&mut rec, &h, None, &x)?;
            run.submit(STAGE, rec)?;
        }
        if let Some(tr) = run.trace.as_deref_mut() {
            // As the golden file and the patch conv store it: NCHW `[n, D, g, g]` (an exact transpose).
            let tok = patches.to_vec()?;
            let mut nchw = vec![0f32; tok.len()];
            for (i, v) in tok.iter().enumerate() {
                let (b, p, ch) = (i / (g * g * d), (i / d) % (g * g), i % d);
                nchw[(b * d + ch) * g * g + p] = *v;
            }
            tr.record("clip_patch_embeds", &[n, d, g, g], &nchw);
        }
        run.trace("clip_embeddings", &[n, t, d], &h)?;
        run.trace("clip_pre_layrnorm", &[n, t, d], &x)?;
        drop((pix, patches, posn, h));

        // x is the residual stream from here on.
        let heads = c.num_attention_heads;
        let scratch = LayerScratch::new(gpu, &b, "clip", rows, d, c.intermediate_size)?;
        for (i, l) in self.layers.iter().enumerate() {
            let mut rec = gpu.record("clip layer");
            l.record(&mut rec, &x, &scratch, n, t, heads, c.act, AttnMask::None)?;
            run.submit(STAGE, rec)?;
            run.trace(&format!("clip_layer{i}_out"), &[n, t, d], &x)?;
        }
        run.trace("clip_last_hidden_state", &[n, t, d], &x)?;
        drop(scratch);
        let cls = ten("clip class tokens", &[n, d])?;
        let pooled = ten("clip pooled", &[n, d])?;
        let embeds = ten("clip image embeds", &[n, c.projection_dim])?;
        {
            let mut rec = gpu.record("clip head");
            let row = (d * 4) as u64;
            for i in 0..n as u64 {
                rec.copy(&x.buf, i * t as u64 * row, &cls.buf, i * row, row)?;
            }
            self.post.record(&mut rec, &cls, None, &pooled)?;
            self.proj.record(&mut rec, &pooled, Act::None, &embeds)?;
            run.submit(STAGE, rec)?;
        }
        let out = ClipOutput {
            image_embeds: embeds.to_vec()?,
            pooled: pooled.to_vec()?,
        };
        if let Some(tr) = run.trace.as_deref_mut() {
            tr.record("clip_pooled_post_layernorm", &[n, d], &out.pooled);
            tr.record(
                "clip_image_embeds",
                &[n, c.projection_dim],
                &out.image_embeds,
            );
        }
        Ok(out)
    }
}

/// Name of the tensor in an embeddings file written by [`write_embeds`].
pub const EMBEDS_KEY: &str = "image_embeds";

/// Writes `image_embeds [n, p]` as a safetensors file (one float32 tensor [`EMBEDS_KEY`]), atomically.
pub fn write_embeds(path: &Path, embeds: &[f32], n: usize, p: usize) -> Result<()> {
    use safetensors::tensor::{Dtype, TensorView};
    if embeds.len() != n * p {
        return Err(Error::internal(format!(
            "image_embeds [{n}, {p}] with {} values",
            embeds.len()
        )));
    }
    let view = TensorView::new(Dtype::F32, vec![n, p], bytemuck::cast_slice(embeds))
        .map_err(|e| Error::internal(format!("image_embeds [{n}, {p}]: {e}")))?;
    let bytes = safetensors::serialize([(EMBEDS_KEY, view)], None)
        .map_err(|e| Error::internal(format!("image_embeds [{n}, {p}]: {e}")))?;
    crate::io::write_atomic(path, &bytes)
}

/// Writes every tensor of `trace` (float32, its recorded shape) to a safetensors file, atomically, so a run
/// can be diffed against a reference case by name.
pub fn write_trace(path: &Path, trace: &Trace) -> Result<()> {
    use safetensors::tensor::{Dtype, TensorView};
    let mut views = Vec::with_capacity(trace.len());
    for name in trace.names() {
        let t = trace
            .get(name)
            .ok_or_else(|| Error::internal(format!("trace tensor {name} vanished")))?;
        let v = TensorView::new(Dtype::F32, t.shape.clone(), bytemuck::cast_slice(&t.data))
            .map_err(|e| Error::internal(format!("trace tensor {name} {:?}: {e}", t.shape)))?;
        views.push((name.to_string(), v));
    }
    let bytes =
        safetensors::serialize(views, None).map_err(|e| Error::internal(format!("trace: {e}")))?;
    crate::io::write_atomic(path, &bytes)
}

/// Which pipeline's CLIP preprocessing to apply to a picture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preprocess {
    /// The multi-view pipeline's (`CLIP_preprocess`: kornia align-corners bicubic).
    Multiview,
    /// The canonicalisation pipeline's (torchvision antialiased bicubic).
    Canonicalize,
}

impl ClipVision {
    /// Preprocesses `img [n, 3, h, w]` in [-1, 1] (as [`read_image`](super::latents::read_image) gives it;
    /// the canonicalisation path maps it back to [0, 1] with `(x + 1) / 2`, within an ulp of `v / 255`) and
    /// encodes it; the trace also gets `clip_pixel_values`.
    pub fn encode_image(
        &self,
        img: &[f32],
        shape: [usize; 4],
        pre: Preprocess,
        trace: Option<&mut Trace>,
    ) -> Result<ClipOutput> {
        use super::preprocess::{clip_preprocess_canonicalize, clip_preprocess_multiview};
        let s = self.cfg.image_size;
        let pixels = match pre {
            Preprocess::Multiview => clip_preprocess_multiview(img, shape, s)?,
            Preprocess::Canonicalize => {
                let x: Vec<f32> = img.iter().map(|v| (v + 1.0) / 2.0).collect();
                clip_preprocess_canonicalize(&x, shape, s)?
            }
        };
        if let Some(tr) = trace {
            tr.record("clip_pixel_values", &[shape[0], 3, s, s], &pixels);
            self.forward(&pixels, shape[0], Some(tr))
        } else {
            self.forward(&pixels, shape[0], None)
        }
    }
}
