//! The latent autoencoder of both diffusion pipelines (diffusers 0.27 `AutoencoderKL`) on the GPU: the
//! encoder (image in [-1, 1] -> moments -> mean / logvar -> latents `mean * scaling_factor`, the mode of
//! the latent distribution) and the decoder (latents -> `post_quant_conv(z / scaling_factor)` -> image in
//! about [-1, 1], not clamped).
//!
//! Blocks, as diffusers computes them (all GroupNorms with `norm_num_groups` groups and eps 1e-6):
//! - ResnetBlock2D without time embedding: `h = conv1(SiLU(GN1 x))`, `h = conv2(SiLU(GN2 h))`,
//!   `out = shortcut(x) + h`, shortcut a 1x1 conv when the channels change (fused into conv2's epilogue).
//! - Downsample2D: zero pad (0, 1, 0, 1), then a 3x3 conv with stride 2 and no padding.
//! - Upsample2D: nearest x2, then a 3x3 conv.
//! - The mid block: resnet, single-head spatial self-attention (GroupNorm, q/k/v linear with bias,
//!   `softmax(q kᵀ / sqrt(C)) v`, out projection, residual), resnet.
//!
//! Linear layers of the attention run as 1x1 convolutions that write channels-last tokens (q|k|v in one)
//! and read them back into NCHW with the residual fused, so no transpose kernel is needed.
//! The host does only exact f32 element steps: slicing mean/logvar off the moments, the logvar clamp and
//! the scaling by `scaling_factor` (as torch does them in f32).
//!
//! Weights come from a diffusers component folder (`config.json` + `diffusion_pytorch_model.safetensors`,
//! the original keys); every key and shape is checked against the layout the config implies before
//! anything is uploaded. They are stored as f32, or with [`Vae::load_with`] and [`WeightPrecision::F16`]
//! the conv weights as f16 (half the device memory, sums still f32; ~1e-3 relative from the f32 result on
//! the golden case).

use crate::error::{Error, Result};
use crate::gpu::{Budget, Gpu, Recorder, Tensor};
use crate::kernels::attention::{record_attention, MAX_HEAD_DIM};
use crate::kernels::conv2d::{conv2d, Conv2dShape};
use crate::kernels::cpu::attention::{AttnMask, AttnShape};
use crate::kernels::group_norm::group_norm;
use crate::kernels::upsample_nearest::upsample_nearest;
pub use crate::nn::device::ForwardStats;
pub use crate::nn::device::WeightPrecision;
use crate::nn::device::{upload_weight, Run};
use crate::nn::trace::Trace;
use crate::nn::weights::{check_layout_lists, TensorFile};
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;

/// GPU time of the encoder is reported under this stage name.
pub const STAGE_ENCODE: &str = "vae encode";
/// GPU time of the decoder is reported under this stage name.
pub const STAGE_DECODE: &str = "vae decode";
/// Every GroupNorm of the VAE (diffusers' `resnet_eps` and the attention's norm).
const NORM_EPS: f32 = 1e-6;
/// diffusers' clamp of the log-variance in `DiagonalGaussianDistribution`.
const LOGVAR_RANGE: (f32, f32) = (-30.0, 20.0);
/// The weights file inside a diffusers component folder.
pub const WEIGHTS_FILE: &str = "diffusion_pytorch_model.safetensors";

/// The `AutoencoderKL` configuration (`vae/config.json`), the fields that shape the network.
#[derive(Debug, Clone, PartialEq)]
pub struct VaeConfig {
    /// Image channels in.
    pub in_channels: usize,
    /// Image channels out.
    pub out_channels: usize,
    /// Latent channels (the moments have twice as many).
    pub latent_channels: usize,
    /// Channels per encoder level (the decoder runs them reversed).
    pub block_out_channels: Vec<usize>,
    /// Resnets per encoder block (decoder blocks have one more).
    pub layers_per_block: usize,
    /// Groups of every GroupNorm.
    pub norm_num_groups: usize,
    /// Latents are `mean * scaling_factor`.
    pub scaling_factor: f32,
    /// Whether the mid blocks have their attention (`mid_block_add_attention`, default true).
    pub mid_attention: bool,
    /// Whether `quant_conv` exists (`use_quant_conv`, default true).
    pub quant_conv: bool,
    /// Whether `post_quant_conv` exists (`use_post_quant_conv`, default true).
    pub post_quant_conv: bool,
}

impl VaeConfig {
    /// Parses a diffusers `AutoencoderKL` config; `shown` names the file in errors. Block types other than
    /// `DownEncoderBlock2D` / `UpDecoderBlock2D` and activations other than SiLU are refused by name.
    pub fn from_json(text: &str, shown: &str) -> Result<VaeConfig> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| Error::format(format!("{shown}: not valid JSON: {e}")))?;
        let bad = |key: &str, what: &str| {
            Error::format(format!(
                "{shown}: {key} = {}: {what}",
                v.get(key).unwrap_or(&Value::Null)
            ))
        };
        if let Some(c) = v.get("_class_name").and_then(Value::as_str) {
            if c != "AutoencoderKL" {
                return Err(bad("_class_name", "expected AutoencoderKL"));
            }
        }
        let uint = |key: &str, default: Option<usize>| -> Result<usize> {
            match v.get(key) {
                None | Some(Value::Null) => {
                    default.ok_or_else(|| bad(key, "missing (a positive integer is required)"))
                }
                Some(x) => match x.as_u64() {
                    Some(n) if n > 0 && n <= 1 << 16 => Ok(n as usize),
                    _ => Err(bad(key, "expected a positive integer up to 65536")),
                },
            }
        };
        let flag = |key: &str| -> Result<bool> {
            match v.get(key) {
                None | Some(Value::Null) => Ok(true),
                Some(Value::Bool(b)) => Ok(*b),
                Some(_) => Err(bad(key, "expected true or false")),
            }
        };
        let block_out_channels: Vec<usize> = match v.get("block_out_channels") {
            Some(Value::Array(a)) if !a.is_empty() && a.len() <= 8 => a
                .iter()
                .map(|x| match x.as_u64() {
                    Some(n) if n > 0 && n <= 1 << 16 => Ok(n as usize),
                    _ => Err(bad("block_out_channels", "expected positive integers")),
                })
                .collect::<Result<_>>()?,
            _ => {
                return Err(bad(
                    "block_out_channels",
                    "expected a list of 1 to 8 channel counts",
                ))
            }
        };
        let levels = block_out_channels.len();
        for (key, want) in [
            ("down_block_types", "DownEncoderBlock2D"),
            ("up_block_types", "UpDecoderBlock2D"),
        ] {
            match v.get(key) {
                None => {}
                Some(Value::Array(a))
                    if a.len() == levels && a.iter().all(|t| t.as_str() == Some(want)) => {}
                Some(_) => {
                    return Err(bad(
                        key,
                        &format!("expected {levels} x {want} (one per block_out_channels entry)"),
                    ))
                }
            }
        }
        if let Some(a) = v.get("act_fn") {
            if a.as_str() != Some("silu") {
                return Err(bad("act_fn", "only silu is supported"));
            }
        }
        let scaling_factor = match v.get("scaling_factor") {
            None | Some(Value::Null) => 0.18215,
            Some(x) => match x.as_f64() {
                Some(f) if f.is_finite() && f > 0.0 => f as f32,
                _ => return Err(bad("scaling_factor", "expected a positive number")),
            },
        };
        for key in ["latents_mean", "latents_std", "shift_factor"] {
            if v.get(key).is_some_and(|x| !x.is_null()) {
                return Err(bad(key, "latent normalisation is not supported"));
            }
        }
        let c = VaeConfig {
            in_channels: uint("in_channels", Some(3))?,
            out_channels: uint("out_channels", Some(3))?,
            latent_channels: uint("latent_channels", Some(4))?,
            layers_per_block: uint("layers_per_block", Some(1))?,
            norm_num_groups: uint("norm_num_groups", Some(32))?,
            block_out_channels,
            scaling_factor,
            mid_attention: flag("mid_block_add_attention")?,
            quant_conv: flag("use_quant_conv")?,
            post_quant_conv: flag("use_post_quant_conv")?,
        };
        if let Some(&ch) = c
            .block_out_channels
            .iter()
            .find(|&&ch| ch % c.norm_num_groups != 0)
        {
            return Err(bad(
                "norm_num_groups",
                &format!("does not divide block_out_channels entry {ch}"),
            ));
        }
        Ok(c)
    }

    /// Reads `<dir>/config.json`.
    pub fn from_dir(dir: &Path) -> Result<VaeConfig> {
        let path = dir.join("config.json");
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&shown, e))?;
        VaeConfig::from_json(&text, &shown)
    }

    /// Image size over latent size per axis (`2^(levels - 1)`).
    pub fn downscale(&self) -> usize {
        1 << (self.block_out_channels.len() - 1)
    }

    /// Every tensor the diffusers state dict of this config holds, with its shape.
    pub fn expected_layout(&self) -> Vec<(String, Vec<usize>)> {
        let mut l = Vec::new();
        let conv = |l: &mut Vec<(String, Vec<usize>)>, k: &str, o: usize, i: usize, ks: usize| {
            l.push((format!("{k}.weight"), vec![o, i, ks, ks]));
            l.push((format!("{k}.bias"), vec![o]));
        };
        let vec1 = |l: &mut Vec<(String, Vec<usize>)>, k: &str, c: usize| {
            l.push((format!("{k}.weight"), vec![c]));
            l.push((format!("{k}.bias"), vec![c]));
        };
        let resnet = |l: &mut Vec<(String, Vec<usize>)>, k: &str, i: usize, o: usize| {
            vec1(l, &format!("{k}.norm1"), i);
            conv(l, &format!("{k}.conv1"), o, i, 3);
            vec1(l, &format!("{k}.norm2"), o);
            conv(l, &format!("{k}.conv2"), o, o, 3);
            if i != o {
                conv(l, &format!("{k}.conv_shortcut"), o, i, 1);
            }
        };
        let mid = |l: &mut Vec<(String, Vec<usize>)>, k: &str, c: usize| {
            resnet(l, &format!("{k}.resnets.0"), c, c);
            if self.mid_attention {
                let a = format!("{k}.attentions.0");
                vec1(l, &format!("{a}.group_norm"), c);
                for p in ["to_q", "to_k", "to_v", "to_out.0"] {
                    l.push((format!("{a}.{p}.weight"), vec![c, c]));
                    l.push((format!("{a}.{p}.bias"), vec![c]));
                }
            }
            resnet(l, &format!("{k}.resnets.1"), c, c);
        };
        let boc = &self.block_out_channels;
        let last = *boc.last().unwrap_or(&1);
        let lat = self.latent_channels;
        // Encoder.
        conv(&mut l, "encoder.conv_in", boc[0], self.in_channels, 3);
        let mut cin = boc[0];
        for (i, &c) in boc.iter().enumerate() {
            for j in 0..self.layers_per_block {
                let k = format!("encoder.down_blocks.{i}.resnets.{j}");
                resnet(&mut l, &k, if j == 0 { cin } else { c }, c);
            }
            if i + 1 < boc.len() {
                conv(
                    &mut l,
                    &format!("encoder.down_blocks.{i}.downsamplers.0.conv"),
                    c,
                    c,
                    3,
                );
            }
            cin = c;
        }
        mid(&mut l, "encoder.mid_block", last);
        vec1(&mut l, "encoder.conv_norm_out", last);
        conv(&mut l, "encoder.conv_out", 2 * lat, last, 3);
        if self.quant_conv {
            conv(&mut l, "quant_conv", 2 * lat, 2 * lat, 1);
        }
        // Decoder.
        if self.post_quant_conv {
            conv(&mut l, "post_quant_conv", lat, lat, 1);
        }
        conv(&mut l, "decoder.conv_in", last, lat, 3);
        mid(&mut l, "decoder.mid_block", last);
        let mut prev = last;
        for (i, &c) in boc.iter().rev().enumerate() {
            for j in 0..=self.layers_per_block {
                let k = format!("decoder.up_blocks.{i}.resnets.{j}");
                resnet(&mut l, &k, if j == 0 { prev } else { c }, c);
            }
            if i + 1 < boc.len() {
                conv(
                    &mut l,
                    &format!("decoder.up_blocks.{i}.upsamplers.0.conv"),
                    c,
                    c,
                    3,
                );
            }
            prev = c;
        }
        vec1(&mut l, "decoder.conv_norm_out", boc[0]);
        conv(&mut l, "decoder.conv_out", self.out_channels, boc[0], 3);
        l
    }
}

/// A convolution's weights (`T`: a device [`Tensor`] or host values).
pub(crate) struct Conv<T> {
    pub(crate) w: T,
    pub(crate) b: T,
    pub(crate) cin: usize,
    pub(crate) cout: usize,
    pub(crate) k: usize,
}

impl<T> Conv<T> {
    /// The geometry for `n` images of `h x w` with this layer's padding `pad` and `stride`.
    pub(crate) fn shape(
        &self,
        n: usize,
        h: usize,
        w: usize,
        stride: usize,
        pad: [usize; 4],
    ) -> Conv2dShape {
        Conv2dShape {
            n,
            cin: self.cin,
            h,
            w,
            cout: self.cout,
            kh: self.k,
            kw: self.k,
            stride,
            pad,
            in_nhwc: false,
            out_nhwc: false,
        }
    }

    /// A 3x3 conv keeps the size with padding 1; a 1x1 conv has none.
    pub(crate) fn same(&self, n: usize, h: usize, w: usize) -> Conv2dShape {
        self.shape(n, h, w, 1, [self.k / 2; 4])
    }
}

/// The end of a ResnetBlock2D, recorded into `rec`: `out = conv2(g2) + shortcut(x)`, where the shortcut is the
/// 1x1 conv written to its tensor when the channels change (`shortcut`), else `x` itself; both convs keep
/// the size of `[n, h, w]`. The VAE's and the UNet's resnets share it.
pub(crate) fn record_resnet_out<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    g2: &'a Tensor,
    conv2: &'a Conv<Tensor>,
    shortcut: Option<(&'a Conv<Tensor>, &'a Tensor)>,
    [n, h, w]: [usize; 3],
    out: &'a Tensor,
) -> Result<()> {
    let residual = match shortcut {
        Some((c, t)) => {
            conv2d(rec, x, &c.w, Some(&c.b), None, &c.same(n, h, w), t)?;
            t
        }
        None => x,
    };
    conv2d(
        rec,
        g2,
        &conv2.w,
        Some(&conv2.b),
        Some(residual),
        &conv2.same(n, h, w),
        out,
    )
}

/// A GroupNorm's affine parameters.
pub(crate) struct Norm<T> {
    pub(crate) gamma: T,
    pub(crate) beta: T,
}

pub(crate) struct Resnet<T> {
    pub(crate) norm1: Norm<T>,
    pub(crate) conv1: Conv<T>,
    pub(crate) norm2: Norm<T>,
    pub(crate) conv2: Conv<T>,
    pub(crate) shortcut: Option<Conv<T>>,
}

pub(crate) struct Attention<T> {
    pub(crate) norm: Norm<T>,
    /// q|k|v as one 1x1 conv `[3C, C, 1, 1]` writing tokens `[n, hw, 3C]`.
    pub(crate) qkv: Conv<T>,
    pub(crate) out: Conv<T>,
}

pub(crate) struct Mid<T> {
    pub(crate) r0: Resnet<T>,
    pub(crate) attn: Option<Attention<T>>,
    pub(crate) r1: Resnet<T>,
}

/// One level: its resnets, then the down- or upsampler's conv (none on the last level).
pub(crate) struct Level<T> {
    pub(crate) resnets: Vec<Resnet<T>>,
    pub(crate) sampler: Option<Conv<T>>,
}

/// Every layer of the VAE, on the device (`Layers<Tensor>`) or on the host (`Layers<Vec<f32>>`, the CPU
/// reference), loaded by one walk of the state dict ([`load_layers`]).
pub(crate) struct Layers<T> {
    pub(crate) enc_conv_in: Conv<T>,
    pub(crate) enc_levels: Vec<Level<T>>,
    pub(crate) enc_mid: Mid<T>,
    pub(crate) enc_norm_out: Norm<T>,
    pub(crate) enc_conv_out: Conv<T>,
    pub(crate) quant_conv: Option<Conv<T>>,
    pub(crate) post_quant_conv: Option<Conv<T>>,
    pub(crate) dec_conv_in: Conv<T>,
    pub(crate) dec_mid: Mid<T>,
    pub(crate) dec_levels: Vec<Level<T>>,
    pub(crate) dec_norm_out: Norm<T>,
    pub(crate) dec_conv_out: Conv<T>,
}

/// Makes a `T` from a tensor's name, shape and values.
/// Builds one tensor from its name, shape and values; the file is there to ask how it stores its tensors.
type Make<'m, T> = dyn Fn(&TensorFile, &str, &[usize], &[f32]) -> Result<T> + 'm;

/// Reads tensors from the file by key (the layout was checked before) and hands them to `make`.
struct Loader<'f, T> {
    file: &'f TensorFile,
    make: &'f Make<'f, T>,
}

impl<T> Loader<'_, T> {
    fn tensor(&self, key: &str, shape: &[usize]) -> Result<T> {
        let data = self.file.f32(key)?;
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::WeightMismatch(format!(
                "{}: tensor {key} holds {} at index {i}",
                self.file.path(),
                data[i]
            )));
        }
        (self.make)(self.file, key, shape, &data)
    }

    fn conv(&self, key: &str, cout: usize, cin: usize, k: usize) -> Result<Conv<T>> {
        Ok(Conv {
            w: self.tensor(&format!("{key}.weight"), &[cout, cin, k, k])?,
            b: self.tensor(&format!("{key}.bias"), &[cout])?,
            cin,
            cout,
            k,
        })
    }

    fn norm(&self, key: &str, c: usize) -> Result<Norm<T>> {
        Ok(Norm {
            gamma: self.tensor(&format!("{key}.weight"), &[c])?,
            beta: self.tensor(&format!("{key}.bias"), &[c])?,
        })
    }

    fn resnet(&self, key: &str, cin: usize, cout: usize) -> Result<Resnet<T>> {
        Ok(Resnet {
            norm1: self.norm(&format!("{key}.norm1"), cin)?,
            conv1: self.conv(&format!("{key}.conv1"), cout, cin, 3)?,
            norm2: self.norm(&format!("{key}.norm2"), cout)?,
            conv2: self.conv(&format!("{key}.conv2"), cout, cout, 3)?,
            shortcut: if cin != cout {
                Some(self.conv(&format!("{key}.conv_shortcut"), cout, cin, 1)?)
            } else {
                None
            },
        })
    }

    fn mid(&self, key: &str, c: usize, with_attention: bool) -> Result<Mid<T>> {
        let attn = if with_attention {
            let a = format!("{key}.attentions.0");
            let mut qkv_w = Vec::with_capacity(3 * c * c);
            let mut qkv_b = Vec::with_capacity(3 * c);
            for p in ["to_q", "to_k", "to_v"] {
                qkv_w.extend_from_slice(&self.file.f32(&format!("{a}.{p}.weight"))?);
                qkv_b.extend_from_slice(&self.file.f32(&format!("{a}.{p}.bias"))?);
            }
            if let Some(i) = qkv_w.iter().chain(&qkv_b).position(|v| !v.is_finite()) {
                return Err(Error::WeightMismatch(format!(
                    "{}: {a} q/k/v weights hold a non-finite value (index {i} of the packed q|k|v)",
                    self.file.path()
                )));
            }
            Some(Attention {
                norm: self.norm(&format!("{a}.group_norm"), c)?,
                qkv: Conv {
                    w: (self.make)(self.file, &format!("{a} qkv"), &[3 * c, c, 1, 1], &qkv_w)?,
                    b: (self.make)(self.file, &format!("{a} qkv bias"), &[3 * c], &qkv_b)?,
                    cin: c,
                    cout: 3 * c,
                    k: 1,
                },
                out: self.conv(&format!("{a}.to_out.0"), c, c, 1)?,
            })
        } else {
            None
        };
        Ok(Mid {
            r0: self.resnet(&format!("{key}.resnets.0"), c, c)?,
            attn,
            r1: self.resnet(&format!("{key}.resnets.1"), c, c)?,
        })
    }
}

/// Reads a diffusers VAE folder: parses `config.json`, checks every key and shape of the weights against
/// the layout the config implies (missing, unexpected and mis-shaped tensors named in one error), then
/// loads every layer through `make`.
pub(crate) fn load_layers<T>(dir: &Path, make: &Make<'_, T>) -> Result<(VaeConfig, Layers<T>)> {
    if !dir.is_dir() {
        return Err(Error::invalid(format!(
            "VAE folder {} does not exist or is not a folder",
            dir.display()
        )));
    }
    let cfg = VaeConfig::from_dir(dir)?;
    let path = dir.join(WEIGHTS_FILE);
    if !path.is_file() {
        return Err(Error::invalid(format!(
            "VAE folder {}: no {WEIGHTS_FILE}",
            dir.display()
        )));
    }
    let file = TensorFile::open(&path)?;
    let have: Vec<(String, Vec<usize>)> = file.layout().into_iter().collect();
    check_layout_lists(&cfg.expected_layout(), &have)
        .map_err(|e| Error::WeightMismatch(format!("{}: {}", path.display(), e.message())))?;
    let ld = Loader { file: &file, make };
    let boc = &cfg.block_out_channels;
    let last = *boc.last().unwrap_or(&1);
    let lat = cfg.latent_channels;
    let mut enc_levels = Vec::new();
    let mut cin = boc[0];
    for (i, &c) in boc.iter().enumerate() {
        let resnets = (0..cfg.layers_per_block)
            .map(|j| {
                ld.resnet(
                    &format!("encoder.down_blocks.{i}.resnets.{j}"),
                    if j == 0 { cin } else { c },
                    c,
                )
            })
            .collect::<Result<_>>()?;
        let sampler = if i + 1 < boc.len() {
            Some(ld.conv(
                &format!("encoder.down_blocks.{i}.downsamplers.0.conv"),
                c,
                c,
                3,
            )?)
        } else {
            None
        };
        enc_levels.push(Level { resnets, sampler });
        cin = c;
    }
    let mut dec_levels = Vec::new();
    let mut prev = last;
    for (i, &c) in boc.iter().rev().enumerate() {
        let resnets = (0..=cfg.layers_per_block)
            .map(|j| {
                ld.resnet(
                    &format!("decoder.up_blocks.{i}.resnets.{j}"),
                    if j == 0 { prev } else { c },
                    c,
                )
            })
            .collect::<Result<_>>()?;
        let sampler = if i + 1 < boc.len() {
            Some(ld.conv(&format!("decoder.up_blocks.{i}.upsamplers.0.conv"), c, c, 3)?)
        } else {
            None
        };
        dec_levels.push(Level { resnets, sampler });
        prev = c;
    }
    let layers = Layers {
        enc_conv_in: ld.conv("encoder.conv_in", boc[0], cfg.in_channels, 3)?,
        enc_levels,
        enc_mid: ld.mid("encoder.mid_block", last, cfg.mid_attention)?,
        enc_norm_out: ld.norm("encoder.conv_norm_out", last)?,
        enc_conv_out: ld.conv("encoder.conv_out", 2 * lat, last, 3)?,
        quant_conv: if cfg.quant_conv {
            Some(ld.conv("quant_conv", 2 * lat, 2 * lat, 1)?)
        } else {
            None
        },
        post_quant_conv: if cfg.post_quant_conv {
            Some(ld.conv("post_quant_conv", lat, lat, 1)?)
        } else {
            None
        },
        dec_conv_in: ld.conv("decoder.conv_in", last, lat, 3)?,
        dec_mid: ld.mid("decoder.mid_block", last, cfg.mid_attention)?,
        dec_levels,
        dec_norm_out: ld.norm("decoder.conv_norm_out", boc[0])?,
        dec_conv_out: ld.conv("decoder.conv_out", cfg.out_channels, boc[0], 3)?,
    };
    Ok((cfg, layers))
}

/// Splits moments `[n, 2L, hw]` into (mean, logvar clamped to [-30, 20], latents = mean * scaling factor),
/// in f32 as diffusers' `DiagonalGaussianDistribution` and the pipelines compute them.
pub(crate) fn split_moments(
    moments: &[f32],
    lat: usize,
    hw: usize,
    scaling_factor: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut mean = Vec::with_capacity(moments.len() / 2);
    let mut logvar = Vec::with_capacity(moments.len() / 2);
    for img in moments.chunks_exact(2 * lat * hw) {
        mean.extend_from_slice(&img[..lat * hw]);
        logvar.extend(
            img[lat * hw..]
                .iter()
                .map(|v| v.clamp(LOGVAR_RANGE.0, LOGVAR_RANGE.1)),
        );
    }
    let latents = mean.iter().map(|v| v * scaling_factor).collect();
    (mean, logvar, latents)
}

/// What [`Vae::encode`] returns, all `[n, latent_channels, h/f, w/f]` except the moments.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    /// `quant_conv` output `[n, 2L, h', w']`: mean channels, then logvar channels.
    pub moments: Vec<f32>,
    /// The distribution's mean (= its mode).
    pub mean: Vec<f32>,
    /// The log-variance, clamped to [-30, 20].
    pub logvar: Vec<f32>,
    /// `mean * scaling_factor`: what the diffusion UNets consume.
    pub latents: Vec<f32>,
    /// `[n, L, h', w']`.
    pub latent_shape: [usize; 4],
}

/// The `AutoencoderKL` on the device.
pub struct Vae {
    gpu: Gpu,
    cfg: VaeConfig,
    net: Layers<Tensor>,
    weights: Arc<Budget>,
}

/// The size of a feature map as it flows through the network.
#[derive(Debug, Clone, Copy)]
struct Size {
    n: usize,
    h: usize,
    w: usize,
}

impl Vae {
    /// Loads a diffusers VAE folder (`config.json`, `diffusion_pytorch_model.safetensors`): the config is
    /// parsed, every key and shape of the weights checked (missing, unexpected and mis-shaped tensors are
    /// named), then the weights are uploaded as the file stores them ([`WeightPrecision::Stored`]).
    pub fn load(gpu: &Gpu, dir: &Path) -> Result<Vae> {
        Vae::load_with(gpu, dir, WeightPrecision::Stored)
    }

    /// [`Vae::load`] with the convolution weights (attention q/k/v and out projections included) stored in
    /// `precision`; biases and GroupNorm parameters stay f32.
    pub fn load_with(gpu: &Gpu, dir: &Path, precision: WeightPrecision) -> Result<Vae> {
        // The mid block's single head (block_out_channels.last(), 512 at full size) fits the attention
        // kernel's head_dim limit; check it from the config alone, before any weight is read.
        let cfg = VaeConfig::from_dir(dir).map_err(|e| match dir.is_dir() {
            true => e,
            false => Error::invalid(format!(
                "VAE folder {} does not exist or is not a folder",
                dir.display()
            )),
        })?;
        let last = *cfg.block_out_channels.last().unwrap_or(&1);
        if cfg.mid_attention && last > MAX_HEAD_DIM {
            return Err(Error::invalid(format!(
                "{}: the mid-block attention is one head of {last} channels; the attention kernel supports \
                 head_dim up to {MAX_HEAD_DIM}",
                dir.display()
            )));
        }
        let budget = Budget::new(u64::MAX);
        // Every tensor of more than one dimension is a conv weight `[cout, cin, k, k]`; the rest are biases
        // and norm parameters.
        let dtype = std::cell::OnceCell::new();
        let make = |file: &TensorFile, name: &str, shape: &[usize], data: &[f32]| match shape.len()
        {
            1 => Tensor::from_slice(gpu, &budget, name, shape, data),
            _ => upload_weight(
                *dtype.get_or_init(|| precision.resolve(file)),
                gpu,
                &budget,
                name,
                shape,
                data,
            ),
        };
        let (cfg, net) = load_layers(dir, &make)?;
        Ok(Vae {
            gpu: gpu.clone(),
            cfg,
            net,
            weights: budget,
        })
    }

    /// Device memory the weights occupy, in bytes.
    pub fn weight_bytes(&self) -> u64 {
        self.weights.used()
    }

    /// The configuration.
    pub fn config(&self) -> &VaeConfig {
        &self.cfg
    }

    fn tensor(&self, b: &Arc<Budget>, name: &str, shape: &[usize]) -> Result<Tensor> {
        Tensor::new(&self.gpu, b, name, shape)
    }

    /// One conv on its own submission.
    fn run_conv(
        &self,
        b: &Arc<Budget>,
        run: &mut Run<'_>,
        stage: &'static str,
        x: &Tensor,
        c: &Conv<Tensor>,
        s: Conv2dShape,
    ) -> Result<Tensor> {
        let (oh, ow) = s.out_size().ok_or_else(|| {
            Error::invalid(format!("VAE conv {s:?}: input smaller than the kernel"))
        })?;
        let out = self.tensor(b, "vae conv out", &[s.n, c.cout, oh, ow])?;
        let mut rec = self.gpu.record("vae conv");
        conv2d(&mut rec, x, &c.w, Some(&c.b), None, &s, &out)?;
        run.submit(stage, rec)?;
        Ok(out)
    }

    /// `GN + SiLU`, then a size-keeping conv.
    #[allow(clippy::too_many_arguments)]
    fn run_norm_conv(
        &self,
        b: &Arc<Budget>,
        run: &mut Run<'_>,
        stage: &'static str,
        x: &Tensor,
        norm: &Norm<Tensor>,
        c: &Conv<Tensor>,
        sz: Size,
    ) -> Result<Tensor> {
        let g = self.tensor(b, "vae norm out", &x.shape)?;
        let out = self.tensor(b, "vae conv out", &[sz.n, c.cout, sz.h, sz.w])?;
        let mut rec = self.gpu.record("vae norm conv");
        self.norm(&mut rec, x, norm, true, &g)?;
        conv2d(
            &mut rec,
            &g,
            &c.w,
            Some(&c.b),
            None,
            &c.same(sz.n, sz.h, sz.w),
            &out,
        )?;
        run.submit(stage, rec)?;
        Ok(out)
    }

    fn norm<'a>(
        &self,
        rec: &mut Recorder<'a>,
        x: &'a Tensor,
        n: &'a Norm<Tensor>,
        silu: bool,
        out: &'a Tensor,
    ) -> Result<()> {
        group_norm(
            rec,
            x,
            &n.gamma,
            &n.beta,
            self.cfg.norm_num_groups,
            NORM_EPS,
            silu,
            out,
        )
    }

    /// ResnetBlock2D (no time embedding), one submission.
    fn resnet(
        &self,
        b: &Arc<Budget>,
        run: &mut Run<'_>,
        stage: &'static str,
        x: &Tensor,
        r: &Resnet<Tensor>,
        sz: Size,
    ) -> Result<Tensor> {
        let (cin, cout) = (r.conv1.cin, r.conv1.cout);
        let shape = [sz.n, cout, sz.h, sz.w];
        let g1 = self.tensor(b, "resnet norm1", &[sz.n, cin, sz.h, sz.w])?;
        let h1 = self.tensor(b, "resnet conv1", &shape)?;
        let g2 = self.tensor(b, "resnet norm2", &shape)?;
        let sc = match &r.shortcut {
            Some(_) => Some(self.tensor(b, "resnet shortcut", &shape)?),
            None => None,
        };
        let out = self.tensor(b, "resnet out", &shape)?;
        let mut rec = self.gpu.record("vae resnet");
        self.norm(&mut rec, x, &r.norm1, true, &g1)?;
        conv2d(
            &mut rec,
            &g1,
            &r.conv1.w,
            Some(&r.conv1.b),
            None,
            &r.conv1.same(sz.n, sz.h, sz.w),
            &h1,
        )?;
        self.norm(&mut rec, &h1, &r.norm2, true, &g2)?;
        let shortcut = r.shortcut.as_ref().zip(sc.as_ref());
        record_resnet_out(
            &mut rec,
            x,
            &g2,
            &r.conv2,
            shortcut,
            [sz.n, sz.h, sz.w],
            &out,
        )?;
        run.submit(stage, rec)?;
        Ok(out)
    }

    /// The single-head spatial self-attention of the mid block with its residual, one submission.
    fn attention(
        &self,
        b: &Arc<Budget>,
        run: &mut Run<'_>,
        stage: &'static str,
        x: &Tensor,
        a: &Attention<Tensor>,
        sz: Size,
    ) -> Result<Tensor> {
        let c = a.out.cout;
        let hw = sz.h * sz.w;
        let g = self.tensor(b, "vae attention norm", &x.shape)?;
        let qkv = self.tensor(b, "vae attention qkv", &[sz.n, hw, 3 * c])?;
        let att = self.tensor(b, "vae attention", &[sz.n, hw, c])?;
        let out = self.tensor(b, "vae attention out", &x.shape)?;
        let mut rec = self.gpu.record("vae attention");
        self.norm(&mut rec, x, &a.norm, false, &g)?;
        let to_tokens = Conv2dShape {
            out_nhwc: true,
            ..a.qkv.same(sz.n, sz.h, sz.w)
        };
        conv2d(
            &mut rec,
            &g,
            &a.qkv.w,
            Some(&a.qkv.b),
            None,
            &to_tokens,
            &qkv,
        )?;
        let shape = AttnShape {
            batch: sz.n,
            heads: 1,
            lq: hw,
            lk: hw,
            head_dim: c,
            q_stride: 3 * c,
            kv_stride: 3 * c,
            mask: AttnMask::None,
        };
        record_attention(&mut rec, &qkv, &qkv, &qkv, &shape, 0, c, 2 * c, &att)?;
        let from_tokens = Conv2dShape {
            in_nhwc: true,
            ..a.out.same(sz.n, sz.h, sz.w)
        };
        conv2d(
            &mut rec,
            &att,
            &a.out.w,
            Some(&a.out.b),
            Some(x),
            &from_tokens,
            &out,
        )?;
        run.submit(stage, rec)?;
        Ok(out)
    }

    fn mid(
        &self,
        b: &Arc<Budget>,
        run: &mut Run<'_>,
        stage: &'static str,
        x: &Tensor,
        m: &Mid<Tensor>,
        sz: Size,
    ) -> Result<Tensor> {
        let mut h = self.resnet(b, run, stage, x, &m.r0, sz)?;
        if let Some(a) = &m.attn {
            h = self.attention(b, run, stage, &h, a, sz)?;
        }
        self.resnet(b, run, stage, &h, &m.r1, sz)
    }

    /// Encodes `n` images `[n, in_channels, h, w]` with values in [-1, 1] (h and w multiples of
    /// [`VaeConfig::downscale`]). With `trace`, records the intermediates under the golden names
    /// (`vae_enc_conv_in`, `vae_enc_down{i}`, `vae_enc_mid`, `vae_enc_conv_out`, `vae_moments`,
    /// `vae_latent_mean`, `vae_latent_logvar`, `vae_latents_scaled`).
    pub fn encode(
        &self,
        images: &[f32],
        shape: [usize; 4],
        trace: Option<&mut Trace>,
    ) -> Result<Encoded> {
        self.encode_timed(images, shape, trace, &mut ForwardStats::default())
    }

    /// [`Vae::encode`], adding the GPU time per kernel to `stats` (stage [`STAGE_ENCODE`]).
    pub fn encode_timed(
        &self,
        images: &[f32],
        [n, c, h, w]: [usize; 4],
        trace: Option<&mut Trace>,
        stats: &mut ForwardStats,
    ) -> Result<Encoded> {
        let cfg = &self.cfg;
        check_encode_input(cfg, images, [n, c, h, w])?;
        let mut progress = |_: f32| true;
        let mut run = Run {
            trace,
            progress: &mut progress,
            stats,
            done: 0.0,
            steps: 1.0,
        };
        let stage = STAGE_ENCODE;
        let b = Budget::new(u64::MAX);
        let lat = cfg.latent_channels;
        let x = Tensor::from_slice(&self.gpu, &b, "vae images", &[n, c, h, w], images)?;
        let mut sz = Size { n, h, w };
        let mut t = self.run_conv(
            &b,
            &mut run,
            stage,
            &x,
            &self.net.enc_conv_in,
            self.net.enc_conv_in.same(n, h, w),
        )?;
        run.trace("vae_enc_conv_in", &t.shape.clone(), &t)?;
        for (i, level) in self.net.enc_levels.iter().enumerate() {
            for r in &level.resnets {
                t = self.resnet(&b, &mut run, stage, &t, r, sz)?;
            }
            if let Some(d) = &level.sampler {
                // Downsample2D: pad (0, 1, 0, 1), stride 2, no other padding.
                t = self.run_conv(
                    &b,
                    &mut run,
                    stage,
                    &t,
                    d,
                    d.shape(n, sz.h, sz.w, 2, [0, 1, 0, 1]),
                )?;
                sz.h = t.shape[2];
                sz.w = t.shape[3];
            }
            run.trace(&format!("vae_enc_down{i}"), &t.shape.clone(), &t)?;
        }
        t = self.mid(&b, &mut run, stage, &t, &self.net.enc_mid, sz)?;
        run.trace("vae_enc_mid", &t.shape.clone(), &t)?;
        t = self.run_norm_conv(
            &b,
            &mut run,
            stage,
            &t,
            &self.net.enc_norm_out,
            &self.net.enc_conv_out,
            sz,
        )?;
        run.trace("vae_enc_conv_out", &t.shape.clone(), &t)?;
        if let Some(q) = &self.net.quant_conv {
            t = self.run_conv(&b, &mut run, stage, &t, q, q.same(n, sz.h, sz.w))?;
        }
        let moments = t.to_vec()?;
        let (mean, logvar, latents) = split_moments(&moments, lat, sz.h * sz.w, cfg.scaling_factor);
        let latent_shape = [n, lat, sz.h, sz.w];
        if let Some(tr) = run.trace.as_deref_mut() {
            tr.record("vae_moments", &[n, 2 * lat, sz.h, sz.w], &moments);
            tr.record("vae_latent_mean", &latent_shape, &mean);
            tr.record("vae_latent_logvar", &latent_shape, &logvar);
            tr.record("vae_latents_scaled", &latent_shape, &latents);
        }
        Ok(Encoded {
            moments,
            mean,
            logvar,
            latents,
            latent_shape,
        })
    }

    /// Decodes scaled latents `[n, latent_channels, h, w]` (what [`Vae::encode`] returns as `latents`)
    /// into images `[n, out_channels, h*f, w*f]` in about [-1, 1], not clamped. With `trace`, records
    /// `vae_dec_post_quant_conv`, `vae_dec_conv_in`, `vae_dec_mid`, `vae_dec_up{i}`, `vae_dec_conv_out`
    /// and `vae_decoded`.
    pub fn decode(
        &self,
        latents: &[f32],
        shape: [usize; 4],
        trace: Option<&mut Trace>,
    ) -> Result<Vec<f32>> {
        self.decode_timed(latents, shape, trace, &mut ForwardStats::default())
    }

    /// [`Vae::decode`], adding the GPU time per kernel to `stats` (stage [`STAGE_DECODE`]).
    pub fn decode_timed(
        &self,
        latents: &[f32],
        [n, c, h, w]: [usize; 4],
        trace: Option<&mut Trace>,
        stats: &mut ForwardStats,
    ) -> Result<Vec<f32>> {
        let cfg = &self.cfg;
        check_decode_input(cfg, latents, [n, c, h, w])?;
        let mut progress = |_: f32| true;
        let mut run = Run {
            trace,
            progress: &mut progress,
            stats,
            done: 0.0,
            steps: 1.0,
        };
        let stage = STAGE_DECODE;
        let b = Budget::new(u64::MAX);
        // decode(z / scaling_factor), in f32 as torch divides.
        let z: Vec<f32> = latents.iter().map(|v| v / cfg.scaling_factor).collect();
        let mut t = Tensor::from_slice(&self.gpu, &b, "vae latents", &[n, c, h, w], &z)?;
        let mut sz = Size { n, h, w };
        if let Some(q) = &self.net.post_quant_conv {
            t = self.run_conv(&b, &mut run, stage, &t, q, q.same(n, h, w))?;
            run.trace("vae_dec_post_quant_conv", &t.shape.clone(), &t)?;
        }
        t = self.run_conv(
            &b,
            &mut run,
            stage,
            &t,
            &self.net.dec_conv_in,
            self.net.dec_conv_in.same(n, h, w),
        )?;
        run.trace("vae_dec_conv_in", &t.shape.clone(), &t)?;
        t = self.mid(&b, &mut run, stage, &t, &self.net.dec_mid, sz)?;
        run.trace("vae_dec_mid", &t.shape.clone(), &t)?;
        for (i, level) in self.net.dec_levels.iter().enumerate() {
            for r in &level.resnets {
                t = self.resnet(&b, &mut run, stage, &t, r, sz)?;
            }
            if let Some(u) = &level.sampler {
                let ch = t.shape[1];
                let up = self.tensor(&b, "vae upsampled", &[n, ch, 2 * sz.h, 2 * sz.w])?;
                sz.h *= 2;
                sz.w *= 2;
                let out = self.tensor(&b, "vae upsample conv", &[n, u.cout, sz.h, sz.w])?;
                let mut rec = self.gpu.record("vae upsample");
                upsample_nearest(&mut rec, &t, &up)?;
                conv2d(
                    &mut rec,
                    &up,
                    &u.w,
                    Some(&u.b),
                    None,
                    &u.same(n, sz.h, sz.w),
                    &out,
                )?;
                run.submit(stage, rec)?;
                t = out;
            }
            run.trace(&format!("vae_dec_up{i}"), &t.shape.clone(), &t)?;
        }
        t = self.run_norm_conv(
            &b,
            &mut run,
            stage,
            &t,
            &self.net.dec_norm_out,
            &self.net.dec_conv_out,
            sz,
        )?;
        let out = t.to_vec()?;
        if let Some(tr) = run.trace.as_deref_mut() {
            tr.record("vae_dec_conv_out", &t.shape, &out);
            tr.record("vae_decoded", &t.shape, &out);
        }
        Ok(out)
    }
}

/// `data` must hold `want` finite values.
fn check_values(what: &str, data: &[f32], want: usize) -> Result<()> {
    if data.len() != want {
        return Err(Error::invalid(format!(
            "{what}: {} values, the shape needs {want}",
            data.len()
        )));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(format!("{what}: value {i} is {}", data[i])));
    }
    Ok(())
}

/// Checks images for [`Vae::encode`]: `[n >= 1, in_channels, h, w]`, sides multiples of the downscale,
/// finite values.
pub(crate) fn check_encode_input(
    cfg: &VaeConfig,
    images: &[f32],
    [n, c, h, w]: [usize; 4],
) -> Result<()> {
    let f = cfg.downscale();
    if n == 0 || c != cfg.in_channels || h == 0 || w == 0 || h % f != 0 || w % f != 0 {
        return Err(Error::invalid(format!(
            "VAE encode: images [{n}, {c}, {h}, {w}]: want [n >= 1, {}, h, w] with h and w positive \
             multiples of {f}",
            cfg.in_channels
        )));
    }
    check_values("VAE encode: image", images, n * c * h * w)?;
    Ok(())
}

/// Checks latents for [`Vae::decode`]: `[n >= 1, latent_channels, h >= 1, w >= 1]`, finite values.
pub(crate) fn check_decode_input(
    cfg: &VaeConfig,
    latents: &[f32],
    [n, c, h, w]: [usize; 4],
) -> Result<()> {
    if n == 0 || c != cfg.latent_channels || h == 0 || w == 0 {
        return Err(Error::invalid(format!(
            "VAE decode: latents [{n}, {c}, {h}, {w}]: want [n >= 1, {}, h >= 1, w >= 1]",
            cfg.latent_channels
        )));
    }
    check_values("VAE decode: latents", latents, n * c * h * w)?;
    Ok(())
}
