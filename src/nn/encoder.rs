//! The camera-modulated ViT encoder on the GPU: DINO ViT (patch embedding, bicubic-resized position table,
//! cls token) whose layers are modulated by a per-view camera embedding, `LN(h) * (1 + scale) + shift`
//! before attention and before the MLP. Output: the condition tokens `[6, 1 + P, D]`, view-major.
//!
//! CPU reference: [`CpuModel`](crate::nn::reference::CpuModel)'s `encode`, op for op.

use crate::error::Result;
use crate::gpu::{Budget, Gpu, Tensor};
use crate::kernels::add::add;
use crate::kernels::attention::record_attention;
use crate::kernels::cpu::attention::{AttnMask, AttnShape};
use crate::kernels::layernorm::Modulation;
use crate::kernels::patch_embed::patch_embed;
use crate::kernels::pos_resize::pos_resize;
use crate::kernels::unary::unary;
use crate::kernels::Act;
use crate::nn::cameras::{CAMERA_DIM, N_VIEWS};
use crate::nn::config::ModelConfig;
use crate::nn::device::{upload, DevLinear, DevNorm, Run};
use crate::nn::load::{load_encoder_base, load_vit_layer};
use crate::nn::weights::Weights;
use std::sync::Arc;

/// GPU time is reported under this stage name.
pub(crate) const STAGE: &str = "encoder";

struct VitLayer {
    ada: DevLinear,
    ln_before: DevNorm,
    qkv: DevLinear,
    attn_out: DevLinear,
    ln_after: DevNorm,
    fc1: DevLinear,
    fc2: DevLinear,
}

/// The encoder's weights on the device.
pub(crate) struct Encoder {
    cls: Tensor,
    pos: Tensor,
    patch_w: Tensor,
    patch_b: Tensor,
    cam0: DevLinear,
    cam2: DevLinear,
    layers: Vec<VitLayer>,
    final_norm: DevNorm,
}

impl Encoder {
    /// Uploads the encoder, one ViT layer at a time (the file pages read for a layer are released after
    /// it, so host memory stays near one layer).
    pub(crate) fn load(
        gpu: &Gpu,
        b: &Arc<Budget>,
        weights: &Weights,
        cfg: &ModelConfig,
    ) -> Result<Encoder> {
        let e = load_encoder_base(weights, cfg)?;
        let (d, p) = (cfg.vit_hidden, cfg.vit_patch_size);
        let n0 = cfg.vit_native_image_size / p;
        let mut enc = Encoder {
            cls: upload(gpu, b, "vit cls", &[d], &e.cls)?,
            pos: upload(gpu, b, "vit pos", &[1, 1 + n0 * n0, d], &e.pos)?,
            patch_w: upload(gpu, b, "vit patch w", &[d, 3, p, p], &e.patch_w)?,
            patch_b: upload(gpu, b, "vit patch b", &[d], &e.patch_b)?,
            cam0: DevLinear::upload(gpu, b, "camera embedder 0", &e.cam0)?,
            cam2: DevLinear::upload(gpu, b, "camera embedder 2", &e.cam2)?,
            layers: Vec::with_capacity(cfg.vit_layers),
            final_norm: DevNorm::upload(gpu, b, "vit final norm", &e.final_norm)?,
        };
        drop(e);
        for i in 0..cfg.vit_layers {
            let l = load_vit_layer(weights, cfg, i)?;
            let n = |s: &str| format!("vit layer {i} {s}");
            enc.layers.push(VitLayer {
                ada: DevLinear::upload(gpu, b, &n("adaLN"), &l.ada)?,
                ln_before: DevNorm::upload(gpu, b, &n("ln before"), &l.ln_before)?,
                qkv: DevLinear::upload(gpu, b, &n("qkv"), &l.qkv)?,
                attn_out: DevLinear::upload(gpu, b, &n("attn out"), &l.attn_out)?,
                ln_after: DevNorm::upload(gpu, b, &n("ln after"), &l.ln_after)?,
                fc1: DevLinear::upload(gpu, b, &n("fc1"), &l.fc1)?,
                fc2: DevLinear::upload(gpu, b, &n("fc2"), &l.fc2)?,
            });
            weights.release_pages();
        }
        Ok(enc)
    }

    /// Submissions [`Encoder::forward`] makes (embedding, one per layer, final norm).
    pub(crate) fn steps(cfg: &ModelConfig) -> usize {
        cfg.vit_layers + 2
    }

    /// Encodes `images` (`[6, 3, S, S]` in [0, 1], checked by the caller) seen by `cameras` (`[6, 16]`):
    /// returns the condition tokens `[6, 1 + P, D]`. The only host step is the pixel normalisation
    /// `2x - 1`, exact in f32, done before the upload.
    pub(crate) fn forward(
        &self,
        gpu: &Gpu,
        c: &ModelConfig,
        images: &[f32],
        cameras: &[f32],
        run: &mut Run<'_>,
    ) -> Result<Tensor> {
        let (s, p) = (c.input_image_size, c.vit_patch_size);
        let n = s / p;
        let n0 = c.vit_native_image_size / p;
        let (v, d, t) = (N_VIEWS, c.vit_hidden, n * n + 1);
        let np = n * n;
        let b = Budget::new(u64::MAX);
        let ten = |name: &str, shape: &[usize]| Tensor::new(gpu, &b, name, shape);

        // Embedding: pixels, patches, position table, cls, camera embedding.
        let pixels: Vec<f32> = images.iter().map(|&x| (x - 0.5) / 0.5).collect();
        let pix = upload(gpu, &b, "pixels", &[v, 3, s, s], &pixels)?;
        let cams = upload(gpu, &b, "cameras", &[v, CAMERA_DIM], cameras)?;
        let proj = ten("patch proj", &[v, np, d])?;
        let pos = ten("pos interp", &[1, t, d])?;
        let pos6 = ten("pos per view", &[v, t, d])?;
        let h = ten("vit hidden", &[v, t, d])?;
        let cam_h = ten("camera hidden", &[v, d])?;
        let cam = ten("camera embedding", &[v, d])?;
        let cam_act = ten("camera silu", &[v, d])?;
        {
            let mut rec = gpu.record("vit embed");
            patch_embed(&mut rec, &pix, &self.patch_w, &self.patch_b, &proj)?;
            let row = (d * 4) as u64;
            if n == n0 {
                rec.copy(&self.pos.buf, 0, &pos.buf, 0, t as u64 * row)?;
            } else {
                rec.copy(&self.pos.buf, 0, &pos.buf, 0, row)?;
                pos_resize(&mut rec, &self.pos, 1, &pos, 1)?;
            }
            for view in 0..v as u64 {
                let vt = view * t as u64 * row;
                rec.copy(&pos.buf, 0, &pos6.buf, vt, t as u64 * row)?;
                rec.copy(&self.cls.buf, 0, &h.buf, vt, row)?;
                rec.copy(
                    &proj.buf,
                    view * np as u64 * row,
                    &h.buf,
                    vt + row,
                    np as u64 * row,
                )?;
            }
            add(&mut rec, &h, &pos6, &h)?;
            self.cam0.record(&mut rec, &cams, Act::Silu, &cam_h)?;
            self.cam2.record(&mut rec, &cam_h, Act::None, &cam)?;
            unary(&mut rec, &cam, Act::Silu, &cam_act)?;
            run.submit(STAGE, rec)?;
        }
        run.trace("enc_pixel_values", &[v, 3, s, s], &pix)?;
        run.trace("enc_patch_proj", &[v, np, d], &proj)?;
        run.trace("enc_pos_embed_interp", &[1, t, d], &pos)?;
        run.trace("enc_embeddings", &[v, t, d], &h)?;
        run.trace("enc_camera_embeddings", &[1, v, d], &cam)?;
        run.trace("enc_adaln_input", &[v, d], &cam)?;
        drop((pix, cams, proj, pos, pos6, cam_h));
        run.step()?;

        let rows = v * t;
        let heads = c.vit_heads;
        let ada = ten("adaLN", &[v, 4 * d])?;
        let x = ten("vit ln", &[rows, d])?;
        let qkv = ten("vit qkv", &[rows, 3 * d])?;
        let att = ten("vit attention", &[rows, d])?;
        let ao = ten("vit attention out", &[rows, d])?;
        let mh = ten("vit mlp hidden", &[rows, c.vit_intermediate])?;
        for (i, l) in self.layers.iter().enumerate() {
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
                mask: AttnMask::None,
            };
            record_attention(&mut rec, &qkv, &qkv, &qkv, &shape, 0, d, 2 * d, &att)?;
            l.attn_out.record(&mut rec, &att, Act::None, &ao)?;
            add(&mut rec, &h, &ao, &h)?;
            l.ln_after.record(&mut rec, &h, Some(m(2)), &x)?;
            l.fc1.record(&mut rec, &x, Act::Gelu, &mh)?;
            l.fc2.record(&mut rec, &mh, Act::None, &ao)?;
            add(&mut rec, &h, &ao, &h)?;
            run.submit(STAGE, rec)?;
            run.trace(&format!("enc_layer{i}_adaln"), &[v, 4 * d], &ada)?;
            run.trace(&format!("enc_layer{i}_out"), &[v, t, d], &h)?;
            run.step()?;
        }
        drop((ada, qkv, att, ao, mh, cam_act));
        // The condition outlives this call's scratch, so it is not counted in its budget.
        let cond = Tensor::new(gpu, &Budget::new(u64::MAX), "condition", &[v, t, d])?;
        {
            let mut rec = gpu.record("vit final norm");
            self.final_norm.record(&mut rec, &h, None, &cond)?;
            run.submit(STAGE, rec)?;
        }
        run.trace("enc_last_hidden_state", &[v, t, d], &cond)?;
        run.trace("tr_image_feats", &[1, v * t, d], &cond)?;
        run.step()?;
        Ok(cond)
    }
}
