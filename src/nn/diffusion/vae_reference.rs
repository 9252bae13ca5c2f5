//! The VAE on the CPU references of the kernels: the graph [`Vae`](super::vae::Vae) records, op for op
//! (`kernels::cpu` conv2d, group_norm, attention, upsample_nearest), over host copies of the same
//! weights loaded by the same walk of the state dict. Tests compare both against the golden run and
//! against each other.

use crate::error::Result;
use crate::kernels::cpu::attention::{attention, AttnMask, AttnShape};
use crate::kernels::cpu::conv2d::{conv2d, Conv2dShape};
use crate::kernels::cpu::group_norm::group_norm;
use crate::kernels::cpu::upsample_nearest::upsample_nearest;
use crate::nn::diffusion::vae::{
    load_layers, split_moments, Attention, Conv, Encoded, Layers, Mid, Norm, Resnet, VaeConfig,
};
use crate::nn::trace::Trace;
use std::path::Path;

/// Same as the GPU graph's GroupNorm eps.
const NORM_EPS: f32 = 1e-6;

/// A feature map on the host: `[n, c, h, w]` values.
struct Map {
    x: Vec<f32>,
    n: usize,
    c: usize,
    h: usize,
    w: usize,
}

impl Map {
    fn shape(&self) -> [usize; 4] {
        [self.n, self.c, self.h, self.w]
    }
}

/// The `AutoencoderKL` on the CPU references.
pub struct CpuVae {
    cfg: VaeConfig,
    net: Layers<Vec<f32>>,
}

impl CpuVae {
    /// Loads a diffusers VAE folder with the checks of [`Vae::load`](super::vae::Vae::load).
    pub fn load(dir: &Path) -> Result<CpuVae> {
        let make = |_: &_, _: &str, _: &[usize], data: &[f32]| Ok(data.to_vec());
        let (cfg, net) = load_layers(dir, &make)?;
        Ok(CpuVae { cfg, net })
    }

    /// The configuration.
    pub fn config(&self) -> &VaeConfig {
        &self.cfg
    }

    fn conv(&self, m: &Map, c: &Conv<Vec<f32>>, s: Conv2dShape, residual: Option<&[f32]>) -> Map {
        let (h, w) = s
            .out_size()
            .expect("VAE conv geometry (checked by the caller)");
        Map {
            x: conv2d(&m.x, &c.w, Some(&c.b), residual, &s),
            n: m.n,
            c: c.cout,
            h,
            w,
        }
    }

    fn norm(&self, m: &Map, n: &Norm<Vec<f32>>, silu: bool) -> Map {
        let x = group_norm(
            &m.x,
            &n.gamma,
            &n.beta,
            m.n,
            m.c,
            m.h * m.w,
            self.cfg.norm_num_groups,
            NORM_EPS,
            silu,
        );
        Map { x, ..*m }
    }

    fn resnet(&self, m: &Map, r: &Resnet<Vec<f32>>) -> Map {
        let g1 = self.norm(m, &r.norm1, true);
        let h1 = self.conv(&g1, &r.conv1, r.conv1.same(m.n, m.h, m.w), None);
        let g2 = self.norm(&h1, &r.norm2, true);
        let sc = r
            .shortcut
            .as_ref()
            .map(|c| self.conv(m, c, c.same(m.n, m.h, m.w), None));
        let residual = sc.as_ref().map_or(&m.x, |s| &s.x);
        self.conv(&g2, &r.conv2, r.conv2.same(m.n, m.h, m.w), Some(residual))
    }

    fn attention(&self, m: &Map, a: &Attention<Vec<f32>>) -> Map {
        let c = m.c;
        let hw = m.h * m.w;
        let g = self.norm(m, &a.norm, false);
        let to_tokens = Conv2dShape {
            out_nhwc: true,
            ..a.qkv.same(m.n, m.h, m.w)
        };
        let qkv = conv2d(&g.x, &a.qkv.w, Some(&a.qkv.b), None, &to_tokens);
        let shape = AttnShape {
            batch: m.n,
            heads: 1,
            lq: hw,
            lk: hw,
            head_dim: c,
            q_stride: 3 * c,
            kv_stride: 3 * c,
            mask: AttnMask::None,
        };
        let att = attention(&qkv, &qkv[c..], &qkv[2 * c..], &shape);
        let from_tokens = Conv2dShape {
            in_nhwc: true,
            ..a.out.same(m.n, m.h, m.w)
        };
        let x = conv2d(&att, &a.out.w, Some(&a.out.b), Some(&m.x), &from_tokens);
        Map { x, ..*m }
    }

    fn mid(&self, m: Map, mid: &Mid<Vec<f32>>) -> Map {
        let mut h = self.resnet(&m, &mid.r0);
        if let Some(a) = &mid.attn {
            h = self.attention(&h, a);
        }
        self.resnet(&h, &mid.r1)
    }

    /// [`Vae::encode`](super::vae::Vae::encode) on the CPU, with the same checks and trace names.
    pub fn encode(
        &self,
        images: &[f32],
        [n, c, h, w]: [usize; 4],
        mut trace: Option<&mut Trace>,
    ) -> Result<Encoded> {
        let cfg = &self.cfg;
        super::vae::check_encode_input(cfg, images, [n, c, h, w])?;
        let mut rec = |name: &str, m: &Map| {
            if let Some(t) = trace.as_deref_mut() {
                t.record(name, &m.shape(), &m.x);
            }
        };
        let net = &self.net;
        let x = Map {
            x: images.to_vec(),
            n,
            c,
            h,
            w,
        };
        let mut t = self.conv(&x, &net.enc_conv_in, net.enc_conv_in.same(n, h, w), None);
        rec("vae_enc_conv_in", &t);
        for (i, level) in net.enc_levels.iter().enumerate() {
            for r in &level.resnets {
                t = self.resnet(&t, r);
            }
            if let Some(d) = &level.sampler {
                t = self.conv(&t, d, d.shape(n, t.h, t.w, 2, [0, 1, 0, 1]), None);
            }
            rec(&format!("vae_enc_down{i}"), &t);
        }
        t = self.mid(t, &net.enc_mid);
        rec("vae_enc_mid", &t);
        let g = self.norm(&t, &net.enc_norm_out, true);
        t = self.conv(
            &g,
            &net.enc_conv_out,
            net.enc_conv_out.same(n, t.h, t.w),
            None,
        );
        rec("vae_enc_conv_out", &t);
        if let Some(q) = &net.quant_conv {
            t = self.conv(&t, q, q.same(n, t.h, t.w), None);
        }
        let lat = cfg.latent_channels;
        let (mean, logvar, latents) = split_moments(&t.x, lat, t.h * t.w, cfg.scaling_factor);
        let latent_shape = [n, lat, t.h, t.w];
        if let Some(tr) = trace {
            tr.record("vae_moments", &t.shape(), &t.x);
            tr.record("vae_latent_mean", &latent_shape, &mean);
            tr.record("vae_latent_logvar", &latent_shape, &logvar);
            tr.record("vae_latents_scaled", &latent_shape, &latents);
        }
        Ok(Encoded {
            moments: t.x,
            mean,
            logvar,
            latents,
            latent_shape,
        })
    }

    /// [`Vae::decode`](super::vae::Vae::decode) on the CPU, with the same checks and trace names.
    pub fn decode(
        &self,
        latents: &[f32],
        [n, c, h, w]: [usize; 4],
        mut trace: Option<&mut Trace>,
    ) -> Result<Vec<f32>> {
        let cfg = &self.cfg;
        super::vae::check_decode_input(cfg, latents, [n, c, h, w])?;
        let mut rec = |name: &str, m: &Map| {
            if let Some(t) = trace.as_deref_mut() {
                t.record(name, &m.shape(), &m.x);
            }
        };
        let net = &self.net;
        let mut t = Map {
            x: latents.iter().map(|v| v / cfg.scaling_factor).collect(),
            n,
            c,
            h,
            w,
        };
        if let Some(q) = &net.post_quant_conv {
            t = self.conv(&t, q, q.same(n, h, w), None);
            rec("vae_dec_post_quant_conv", &t);
        }
        t = self.conv(&t, &net.dec_conv_in, net.dec_conv_in.same(n, h, w), None);
        rec("vae_dec_conv_in", &t);
        t = self.mid(t, &net.dec_mid);
        rec("vae_dec_mid", &t);
        for (i, level) in net.dec_levels.iter().enumerate() {
            for r in &level.resnets {
                t = self.resnet(&t, r);
            }
            if let Some(u) = &level.sampler {
                let up = Map {
                    x: upsample_nearest(&t.x, t.n * t.c, t.h, t.w),
                    h: 2 * t.h,
                    w: 2 * t.w,
                    ..t
                };
                t = self.conv(&up, u, u.same(n, up.h, up.w), None);
            }
            rec(&format!("vae_dec_up{i}"), &t);
        }
        let g = self.norm(&t, &net.dec_norm_out, true);
        t = self.conv(
            &g,
            &net.dec_conv_out,
            net.dec_conv_out.same(n, t.h, t.w),
            None,
        );
        rec("vae_dec_conv_out", &t);
        rec("vae_decoded", &t);
        Ok(t.x)
    }
}
