//! The S-LRM on the GPU: the graph of [`CpuModel`](super::reference::CpuModel), op for op, on the WGSL
//! kernels.
//!
//! Weights are uploaded once by [`Model::load`] (LoRA merged at load, scale `1/r`, exactly as the CPU
//! reference merges them, so both graphs see bit-identical weights). [`Model::forward`] records one
//! submission per stage (embedding, each ViT layer, each transformer block, the output head) and reports
//! progress between them. The only step on the host is the pixel normalisation `2x - 1` of the input, which
//! is exact in f32 and is done before the upload.

use crate::error::{Error, Result};
use crate::gpu::Tensor;
use crate::gpu::{Budget, Gpu, Recorder};
use crate::kernels::add::add;
use crate::kernels::attention::record_attention;
use crate::kernels::conv_transpose::conv_transpose2x2;
use crate::kernels::cpu::attention::AttnShape;
use crate::kernels::layernorm::{layernorm, Modulation};
use crate::kernels::matmul::record_matmul;
use crate::kernels::patch_embed::patch_embed;
use crate::kernels::pos_resize::pos_resize;
use crate::kernels::unary::unary;
use crate::kernels::Act;
use crate::nn::cameras::{CAMERA_DIM, N_VIEWS};
use crate::nn::config::ModelConfig;
use crate::nn::gpu_field::{DeviceDecoder, GpuTriplaneField};
use crate::nn::reference::{
    adapter_merged, load_attn, load_block, load_encoder_base, load_transformer_base,
    load_vit_layer, Branch, Decoder, Linear, Norm, Trace,
};
use crate::nn::weights::Weights;
use std::sync::Arc;

/// A Linear layer on the device: `w [out, in]`, optional `b [out]`.
pub(crate) struct DevLinear {
    pub(crate) w: Tensor,
    pub(crate) b: Option<Tensor>,
    pub(crate) inp: usize,
    pub(crate) out: usize,
}

impl DevLinear {
    pub(crate) fn upload(gpu: &Gpu, budget: &Arc<Budget>, name: &str, l: &Linear) -> Result<Self> {
        Ok(DevLinear {
            w: Tensor::from_slice(gpu, budget, name, &[l.out, l.inp], &l.w)?,
            b: match &l.b {
                Some(b) => Some(Tensor::from_slice(
                    gpu,
                    budget,
                    &format!("{name} bias"),
                    &[l.out],
                    b,
                )?),
                None => None,
            },
            inp: l.inp,
            out: l.out,
        })
    }

    fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        x: &'a Tensor,
        act: Act,
        out: &'a Tensor,
    ) -> Result<()> {
        record_matmul(rec, x, &self.w, self.b.as_ref(), None, act, out)
    }
}

struct DevNorm {
    gamma: Tensor,
    beta: Tensor,
    eps: f32,
}

impl DevNorm {
    fn upload(gpu: &Gpu, budget: &Arc<Budget>, name: &str, n: &Norm) -> Result<Self> {
        let d = n.gamma.len();
        Ok(DevNorm {
            gamma: Tensor::from_slice(gpu, budget, &format!("{name} gamma"), &[d], &n.gamma)?,
            beta: Tensor::from_slice(gpu, budget, &format!("{name} beta"), &[d], &n.beta)?,
            eps: n.eps,
        })
    }

    fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        x: &'a Tensor,
        m: Option<Modulation<'a>>,
        out: &'a Tensor,
    ) -> Result<()> {
        layernorm(rec, x, &self.gamma, &self.beta, self.eps, m, out)
    }
}

struct DevVitLayer {
    ada: DevLinear,
    ln_before: DevNorm,
    qkv: DevLinear,
    attn_out: DevLinear,
    ln_after: DevNorm,
    fc1: DevLinear,
    fc2: DevLinear,
}

struct DevEncoder {
    cls: Tensor,
    pos: Tensor,
    patch_w: Tensor,
    patch_b: Tensor,
    cam0: DevLinear,
    cam2: DevLinear,
    layers: Vec<DevVitLayer>,
    final_norm: DevNorm,
}

/// The LoRA-affected projections of one transformer block (one copy per branch).
struct DevAttn {
    cross_q: DevLinear,
    cross_kv: DevLinear,
    cross_out: DevLinear,
    self_qkv: DevLinear,
    self_out: DevLinear,
}

struct DevBlock {
    norm1: DevNorm,
    norm2: DevNorm,
    norm3: DevNorm,
    mlp0: DevLinear,
    mlp3: DevLinear,
    attn: DevAttn,
}

struct DevTransformer {
    pos_embed: Tensor,
    blocks: Vec<DevBlock>,
    norm: DevNorm,
    deconv_w: Tensor,
    deconv_b: Tensor,
}

/// Triplanes on the device, `[3, C, R, R]` (plane 0 = (x, y), 1 = (x, z), 2 = (z, y)).
pub struct Planes {
    pub(crate) tensor: Tensor,
    channels: usize,
    res: usize,
}

impl Planes {
    /// Uploads host planes `[3, channels, res, res]` (e.g. the golden `planes`).
    pub fn from_host(gpu: &Gpu, data: &[f32], channels: usize, res: usize) -> Result<Planes> {
        let want = 3 * channels * res * res;
        if data.len() != want || channels == 0 || res == 0 {
            return Err(Error::invalid(format!(
                "planes: {} values, expected 3 x {channels} x {res} x {res} = {want}",
                data.len()
            )));
        }
        let budget = Budget::new(u64::MAX);
        Ok(Planes {
            tensor: Tensor::from_slice(gpu, &budget, "triplanes", &[3, channels, res, res], data)?,
            channels,
            res,
        })
    }

    /// Channels per plane.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Plane resolution.
    pub fn res(&self) -> usize {
        self.res
    }

    /// Copies the planes to the host, `[3, C, R, R]` row-major.
    pub fn download(&self) -> Result<Vec<f32>> {
        self.tensor.to_vec()
    }
}

/// GPU time of a forward pass per stage ("encoder", "transformer"), with per-kernel detail.
#[derive(Debug, Clone, Default)]
pub struct ForwardStats {
    /// (stage, timings) in first-seen order.
    pub stages: Vec<(&'static str, crate::gpu::Timings)>,
}

impl ForwardStats {
    fn add(&mut self, stage: &'static str, t: &crate::gpu::Timings) {
        match self.stages.iter_mut().find(|s| s.0 == stage) {
            Some(s) => s.1.merge(t),
            None => self.stages.push((stage, t.clone())),
        }
    }
}

/// The S-LRM with its weights on the device.
pub struct Model {
    gpu: Gpu,
    cfg: ModelConfig,
    encoder: DevEncoder,
    transformer: DevTransformer,
    /// Per block, the adapter branch's LoRA-affected projections (the rest is shared with the main branch).
    adapter: Option<Vec<DevAttn>>,
    decoder: Arc<DeviceDecoder>,
    weight_bytes: u64,
}

fn up(gpu: &Gpu, b: &Arc<Budget>, name: &str, shape: &[usize], data: &[f32]) -> Result<Tensor> {
    Tensor::from_slice(gpu, b, name, shape, data)
}

fn upload_attn(
    gpu: &Gpu,
    b: &Arc<Budget>,
    l: usize,
    attn: &crate::nn::reference::Attn,
    tag: &str,
) -> Result<DevAttn> {
    let n = |s: &str| format!("{tag} block {l} {s}");
    Ok(DevAttn {
        cross_q: DevLinear::upload(gpu, b, &n("cross q"), &attn.cross_q)?,
        cross_kv: DevLinear::upload(gpu, b, &n("cross kv"), &attn.cross_kv)?,
        cross_out: DevLinear::upload(gpu, b, &n("cross out"), &attn.cross_out)?,
        self_qkv: DevLinear::upload(gpu, b, &n("self qkv"), &attn.self_qkv)?,
        self_out: DevLinear::upload(gpu, b, &n("self out"), &attn.self_out)?,
    })
}

impl Model {
    /// Uploads every tensor of `weights` (layout checked against its config; LoRA merged with scale
    /// `1/r`). `adapter` (a safetensors with only the `transformer.*_lora_A/_B` tensors, e.g. the StdGEN++
    /// face branch) adds a second copy of just the LoRA-affected transformer projections, merged from the
    /// base weights and the adapter's factors, used by [`Branch::Adapter`]; it needs base weights with
    /// unmerged LoRA.
    pub fn load(gpu: &Gpu, weights: &Weights, adapter: Option<&Weights>) -> Result<Model> {
        let cfg = weights.config().clone();
        cfg.validate()?;
        weights.check_layout(&cfg)?;
        if cfg.camera_dim != CAMERA_DIM {
            return Err(Error::invalid(format!(
                "model config: camera_dim {} (the input cameras have {CAMERA_DIM} values)",
                cfg.camera_dim
            )));
        }
        if adapter.is_some() && weights.lora_merged() {
            return Err(Error::invalid(
                "a LoRA adapter needs base weights with unmerged LoRA; these have it merged",
            ));
        }
        let b = Budget::new(u64::MAX);
        // The host structs are the CPU reference's, so packing and LoRA merging are shared code. They are
        // built one layer at a time and dropped once uploaded, and the file pages read for a layer are
        // released after it, so host memory stays near one copy of the weights (the device's) plus a layer.
        let encoder = {
            let e = load_encoder_base(weights, &cfg)?;
            let (d, p) = (cfg.vit_hidden, cfg.vit_patch_size);
            let n0 = cfg.vit_native_image_size / p;
            let mut enc = DevEncoder {
                cls: up(gpu, &b, "vit cls", &[d], &e.cls)?,
                pos: up(gpu, &b, "vit pos", &[1, 1 + n0 * n0, d], &e.pos)?,
                patch_w: up(gpu, &b, "vit patch w", &[d, 3, p, p], &e.patch_w)?,
                patch_b: up(gpu, &b, "vit patch b", &[d], &e.patch_b)?,
                cam0: DevLinear::upload(gpu, &b, "camera embedder 0", &e.cam0)?,
                cam2: DevLinear::upload(gpu, &b, "camera embedder 2", &e.cam2)?,
                layers: Vec::with_capacity(cfg.vit_layers),
                final_norm: DevNorm::upload(gpu, &b, "vit final norm", &e.final_norm)?,
            };
            drop(e);
            for i in 0..cfg.vit_layers {
                let l = load_vit_layer(weights, &cfg, i)?;
                let n = |s: &str| format!("vit layer {i} {s}");
                enc.layers.push(DevVitLayer {
                    ada: DevLinear::upload(gpu, &b, &n("adaLN"), &l.ada)?,
                    ln_before: DevNorm::upload(gpu, &b, &n("ln before"), &l.ln_before)?,
                    qkv: DevLinear::upload(gpu, &b, &n("qkv"), &l.qkv)?,
                    attn_out: DevLinear::upload(gpu, &b, &n("attn out"), &l.attn_out)?,
                    ln_after: DevNorm::upload(gpu, &b, &n("ln after"), &l.ln_after)?,
                    fc1: DevLinear::upload(gpu, &b, &n("fc1"), &l.fc1)?,
                    fc2: DevLinear::upload(gpu, &b, &n("fc2"), &l.fc2)?,
                });
                weights.release_pages();
            }
            enc
        };
        let (e, lo, ch) = (cfg.transformer_dim, cfg.triplane_low_res, cfg.triplane_dim);
        let transformer = {
            let t = load_transformer_base(weights, &cfg)?;
            let mut tr = DevTransformer {
                pos_embed: up(gpu, &b, "transformer pos", &[3 * lo * lo, e], &t.pos_embed)?,
                blocks: Vec::with_capacity(cfg.transformer_layers),
                norm: DevNorm::upload(gpu, &b, "transformer norm", &t.norm)?,
                deconv_w: up(gpu, &b, "deconv w", &[e, ch, 2, 2], &t.deconv_w)?,
                deconv_b: up(gpu, &b, "deconv b", &[ch], &t.deconv_b)?,
            };
            drop(t);
            for i in 0..cfg.transformer_layers {
                let blk = load_block(weights, &cfg, i, &|key| weights.merged(key))?;
                let n = |s: &str| format!("block {i} {s}");
                tr.blocks.push(DevBlock {
                    norm1: DevNorm::upload(gpu, &b, &n("norm1"), &blk.norm1)?,
                    norm2: DevNorm::upload(gpu, &b, &n("norm2"), &blk.norm2)?,
                    norm3: DevNorm::upload(gpu, &b, &n("norm3"), &blk.norm3)?,
                    mlp0: DevLinear::upload(gpu, &b, &n("mlp0"), &blk.mlp0)?,
                    mlp3: DevLinear::upload(gpu, &b, &n("mlp3"), &blk.mlp3)?,
                    attn: upload_attn(gpu, &b, i, &blk.attn, "main")?,
                });
                weights.release_pages();
            }
            tr
        };
        let adapter = match adapter {
            None => None,
            Some(a) => {
                let scale = cfg.lora_scale;
                let mut v = Vec::with_capacity(cfg.transformer_layers);
                for i in 0..cfg.transformer_layers {
                    // Only the LoRA-adapted projections: the rest of the block is the main branch's.
                    let attn = load_attn(&cfg, i, &|key| adapter_merged(weights, a, key, scale))?;
                    v.push(upload_attn(gpu, &b, i, &attn, "adapter")?);
                    weights.release_pages();
                    a.release_pages();
                }
                Some(v)
            }
        };
        let decoder = Arc::new(DeviceDecoder::new(
            gpu,
            &b,
            Arc::new(Decoder::load(weights, &cfg)?),
            cfg.triplane_high_res,
        )?);
        Ok(Model {
            gpu: gpu.clone(),
            cfg,
            encoder,
            transformer,
            adapter,
            decoder,
            weight_bytes: b.used(),
        })
    }

    /// The model config.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Whether a second adapter was loaded.
    pub fn has_adapter(&self) -> bool {
        self.adapter.is_some()
    }

    /// Device bytes held by the weights.
    pub fn weight_bytes(&self) -> u64 {
        self.weight_bytes
    }

    /// The triplane field of `planes` on this model's decoder (device resident; its CPU methods use the
    /// CPU reference on a host copy of the planes).
    pub fn field(&self, planes: Planes) -> Result<GpuTriplaneField> {
        GpuTriplaneField::new(self.decoder.clone(), planes)
    }

    /// Runs encoder and transformer on `images` (`[6, 3, S, S]`, RGB in [0,1], S = `input_image_size`) and
    /// `cameras` (`[6, 16]`), returning the triplanes `[3, C, 2L, 2L]` on the device. With `trace`, every
    /// intermediate the CPU reference records is downloaded under the same golden name and shape.
    /// `progress` is called with the fraction done between submissions; returning false cancels
    /// ([`Error::Cancelled`]).
    pub fn forward(
        &self,
        images: &[f32],
        cameras: &[f32],
        branch: Branch,
        trace: Option<&mut Trace>,
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Result<Planes> {
        self.forward_timed(
            images,
            cameras,
            branch,
            trace,
            progress,
            &mut ForwardStats::default(),
        )
    }

    /// [`Model::forward`] that also accumulates the GPU time of each stage into `stats`.
    pub fn forward_timed(
        &self,
        images: &[f32],
        cameras: &[f32],
        branch: Branch,
        mut trace: Option<&mut Trace>,
        progress: &mut dyn FnMut(f32) -> bool,
        stats: &mut ForwardStats,
    ) -> Result<Planes> {
        let c = &self.cfg;
        let gpu = &self.gpu;
        let (s, p) = (c.input_image_size, c.vit_patch_size);
        let n = s / p;
        let n0 = c.vit_native_image_size / p;
        let (v, d, t) = (N_VIEWS, c.vit_hidden, n * n + 1);
        let np = n * n;
        crate::nn::reference::check_forward_inputs(images, cameras, s)?;
        let attn_of = |i: usize| -> Result<&DevAttn> {
            match branch {
                Branch::Main => Ok(&self.transformer.blocks[i].attn),
                Branch::Adapter => self.adapter.as_ref().map(|a| &a[i]).ok_or_else(|| {
                    Error::invalid("forward: Branch::Adapter requested but no adapter was loaded")
                }),
            }
        };
        attn_of(0)?;
        let steps = (c.vit_layers + c.transformer_layers + 3) as f32;
        let mut done = 0f32;
        let mut step = |done: &mut f32| -> Result<()> {
            *done += 1.0;
            if progress(*done / steps) {
                Ok(())
            } else {
                Err(Error::Cancelled)
            }
        };
        let b = Budget::new(u64::MAX);
        let ten = |name: &str, shape: &[usize]| Tensor::new(gpu, &b, name, shape);
        let mut get = |name: &str, shape: &[usize], x: &Tensor| -> Result<()> {
            if let Some(tr) = trace.as_deref_mut() {
                tr.record(name, shape, &x.to_vec()?);
            }
            Ok(())
        };

        // Embedding: pixels, patches, position table, cls, camera embedding.
        let pixels: Vec<f32> = images.iter().map(|&x| (x - 0.5) / 0.5).collect();
        let pix = up(gpu, &b, "pixels", &[v, 3, s, s], &pixels)?;
        let cams = up(gpu, &b, "cameras", &[v, CAMERA_DIM], cameras)?;
        let proj = ten("patch proj", &[v, np, d])?;
        let pos = ten("pos interp", &[1, t, d])?;
        let pos6 = ten("pos per view", &[v, t, d])?;
        let h = ten("vit hidden", &[v, t, d])?;
        let cam_h = ten("camera hidden", &[v, d])?;
        let cam = ten("camera embedding", &[v, d])?;
        let cam_act = ten("camera silu", &[v, d])?;
        let en = &self.encoder;
        {
            let mut rec = gpu.record("vit embed");
            patch_embed(&mut rec, &pix, &en.patch_w, &en.patch_b, &proj)?;
            let row = (d * 4) as u64;
            if n == n0 {
                rec.copy(&en.pos.buf, 0, &pos.buf, 0, t as u64 * row)?;
            } else {
                rec.copy(&en.pos.buf, 0, &pos.buf, 0, row)?;
                pos_resize(&mut rec, &en.pos, 1, &pos, 1)?;
            }
            for view in 0..v as u64 {
                let vt = view * t as u64 * row;
                rec.copy(&pos.buf, 0, &pos6.buf, vt, t as u64 * row)?;
                rec.copy(&en.cls.buf, 0, &h.buf, vt, row)?;
                rec.copy(
                    &proj.buf,
                    view * np as u64 * row,
                    &h.buf,
                    vt + row,
                    np as u64 * row,
                )?;
            }
            add(&mut rec, &h, &pos6, &h)?;
            en.cam0.record(&mut rec, &cams, Act::Silu, &cam_h)?;
            en.cam2.record(&mut rec, &cam_h, Act::None, &cam)?;
            unary(&mut rec, &cam, Act::Silu, &cam_act)?;
            stats.add("encoder", &rec.submit()?);
        }
        get("enc_pixel_values", &[v, 3, s, s], &pix)?;
        get("enc_patch_proj", &[v, np, d], &proj)?;
        get("enc_pos_embed_interp", &[1, t, d], &pos)?;
        get("enc_embeddings", &[v, t, d], &h)?;
        get("enc_camera_embeddings", &[1, v, d], &cam)?;
        get("enc_adaln_input", &[v, d], &cam)?;
        drop((pix, cams, proj, pos, pos6, cam_h));
        step(&mut done)?;

        let rows = v * t;
        let heads = c.vit_heads;
        let ada = ten("adaLN", &[v, 4 * d])?;
        let x = ten("vit ln", &[rows, d])?;
        let qkv = ten("vit qkv", &[rows, 3 * d])?;
        let att = ten("vit attention", &[rows, d])?;
        let ao = ten("vit attention out", &[rows, d])?;
        let mh = ten("vit mlp hidden", &[rows, c.vit_intermediate])?;
        for (i, l) in en.layers.iter().enumerate() {
            let mut rec = gpu.record("vit layer");
            l.ada.record(&mut rec, &cam_act, Act::None, &ada)?;
            let m = |k: usize| Modulation {
                ada: &ada,
                shift_offset: k * d,
                scale_offset: (k + 1) * d,
                rows_per_group: t,
                stride: 4 * d,
            };
            l.ln_before.record(&mut rec, &h, Some(m(0)), &x)?;
            l.qkv.record(&mut rec, &x, Act::None, &qkv)?;
            let shape = AttnShape {
                batch: v,
                heads,
                lq: t,
                lk: t,
                head_dim: d / heads,
                q_stride: 3 * d,
                kv_stride: 3 * d,
            };
            record_attention(&mut rec, &qkv, &qkv, &qkv, &shape, 0, d, 2 * d, &att)?;
            l.attn_out.record(&mut rec, &att, Act::None, &ao)?;
            add(&mut rec, &h, &ao, &h)?;
            l.ln_after.record(&mut rec, &h, Some(m(2)), &x)?;
            l.fc1.record(&mut rec, &x, Act::Gelu, &mh)?;
            l.fc2.record(&mut rec, &mh, Act::None, &ao)?;
            add(&mut rec, &h, &ao, &h)?;
            stats.add("encoder", &rec.submit()?);
            get(&format!("enc_layer{i}_adaln"), &[v, 4 * d], &ada)?;
            get(&format!("enc_layer{i}_out"), &[v, t, d], &h)?;
            step(&mut done)?;
        }
        drop((ada, qkv, att, ao, mh, cam_act));
        let cond = ten("condition", &[v, t, d])?;
        {
            let mut rec = gpu.record("vit final norm");
            en.final_norm.record(&mut rec, &h, None, &cond)?;
            stats.add("encoder", &rec.submit()?);
        }
        get("enc_last_hidden_state", &[v, t, d], &cond)?;
        get("tr_image_feats", &[1, v * t, d], &cond)?;
        drop((h, x));
        step(&mut done)?;

        // Triplane transformer.
        let tr = &self.transformer;
        let (e, lo) = (c.transformer_dim, c.triplane_low_res);
        let n_tok = 3 * lo * lo;
        let n_cond = v * t;
        let th = c.transformer_heads;
        let hd = e / th;
        let tx = ten("tokens", &[n_tok, e])?;
        let n1 = ten("norm1", &[n_tok, e])?;
        let q = ten("cross q", &[n_tok, e])?;
        let kv = ten("cross kv", &[n_cond, 2 * e])?;
        let a = ten("transformer attention", &[n_tok, e])?;
        let ca = ten("cross attn", &[n_tok, e])?;
        let n2 = ten("norm2", &[n_tok, e])?;
        let sqkv = ten("self qkv", &[n_tok, 3 * e])?;
        let sa = ten("self attn", &[n_tok, e])?;
        let n3 = ten("norm3", &[n_tok, e])?;
        let mh = ten("transformer mlp hidden", &[n_tok, c.transformer_mlp_dim])?;
        let mo = ten("transformer mlp", &[n_tok, e])?;
        for (i, blk) in tr.blocks.iter().enumerate() {
            let at = attn_of(i)?;
            let mut rec = gpu.record("transformer block");
            if i == 0 {
                rec.copy(&tr.pos_embed.buf, 0, &tx.buf, 0, (n_tok * e * 4) as u64)?;
            }
            blk.norm1.record(&mut rec, &tx, None, &n1)?;
            at.cross_q.record(&mut rec, &n1, Act::None, &q)?;
            at.cross_kv.record(&mut rec, &cond, Act::None, &kv)?;
            let shape = AttnShape {
                batch: 1,
                heads: th,
                lq: n_tok,
                lk: n_cond,
                head_dim: hd,
                q_stride: e,
                kv_stride: 2 * e,
            };
            record_attention(&mut rec, &q, &kv, &kv, &shape, 0, 0, e, &a)?;
            at.cross_out.record(&mut rec, &a, Act::None, &ca)?;
            add(&mut rec, &tx, &ca, &tx)?;
            blk.norm2.record(&mut rec, &tx, None, &n2)?;
            at.self_qkv.record(&mut rec, &n2, Act::None, &sqkv)?;
            let shape = AttnShape {
                batch: 1,
                heads: th,
                lq: n_tok,
                lk: n_tok,
                head_dim: hd,
                q_stride: 3 * e,
                kv_stride: 3 * e,
            };
            record_attention(&mut rec, &sqkv, &sqkv, &sqkv, &shape, 0, e, 2 * e, &a)?;
            at.self_out.record(&mut rec, &a, Act::None, &sa)?;
            add(&mut rec, &tx, &sa, &tx)?;
            blk.norm3.record(&mut rec, &tx, None, &n3)?;
            blk.mlp0.record(&mut rec, &n3, Act::Gelu, &mh)?;
            blk.mlp3.record(&mut rec, &mh, Act::None, &mo)?;
            add(&mut rec, &tx, &mo, &tx)?;
            stats.add("transformer", &rec.submit()?);
            if i == 0 {
                for (name, x) in [
                    ("norm1", &n1),
                    ("cross_attn", &ca),
                    ("norm2", &n2),
                    ("self_attn", &sa),
                    ("norm3", &n3),
                    ("mlp", &mo),
                ] {
                    get(&format!("tr_layer0_{name}"), &[1, n_tok, e], x)?;
                }
            }
            get(&format!("tr_layer{i}_out"), &[1, n_tok, e], &tx)?;
            step(&mut done)?;
        }
        drop((n1, q, kv, a, ca, n2, sqkv, sa, n3, mh, mo, cond));
        let ch = c.triplane_dim;
        let hi = 2 * lo;
        let xn = ten("transformer norm", &[3, lo * lo, e])?;
        // The planes outlive this call, so they are not counted in the forward pass's scratch budget.
        let planes = Tensor::new(gpu, &Budget::new(u64::MAX), "triplanes", &[3, ch, hi, hi])?;
        {
            let mut rec = gpu.record("triplane head");
            tr.norm.record(&mut rec, &tx, None, &xn)?;
            conv_transpose2x2(&mut rec, &xn, &tr.deconv_w, &tr.deconv_b, &planes)?;
            stats.add("transformer", &rec.submit()?);
        }
        get("tr_norm_out", &[1, n_tok, e], &xn)?;
        get("tr_deconv_out", &[3, ch, hi, hi], &planes)?;
        get("planes", &[1, 3, ch, hi, hi], &planes)?;
        step(&mut done)?;
        Ok(Planes {
            tensor: planes,
            channels: ch,
            res: hi,
        })
    }
}
