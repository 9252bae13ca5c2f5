//! StdGEN's A-pose canonicalization pipeline (`canonicalize/pipeline_canonicalize.py`) on the GPU: one picture
//! of a character in any pose in, the A-pose front image out.
//!
//! As the original runs it (see `golden/canon_tiny/README.md`):
//! - The input image `[1, 3, H, W]` in [0, 1] (composited on white). Its latents
//!   `vae.encode(2x - 1).mode() * scaling_factor`; its CLIP image embedding (torchvision antialiased bicubic
//!   resize, CLIP mean/std) becomes the main UNet's context `[zeros, embeds]` (one token per row).
//! - The reference UNet's context is the text embedding of `["", "high quality, best quality"]`, a constant
//!   of the released model (computed once, see [`CanonicalizePipeline::with_text_context`]).
//! - Per step: the reference UNet on `cat([image latents] * 2)` stores every transformer's `LN1 x`; the main
//!   UNet on `cat([latents] * 2)` attends over its own and the stored tokens; guidance `u + g (c - u)`; the DDIM
//!   step (eta 0 in the released settings).
//! - The output is `clamp(decode(latents) / 2 + 0.5, 0, 1)`.

use super::clip::ClipVision;
use super::ddim::{Ddim, DdimConfig, VarianceNoise};
use super::multiview::check_components;
use super::preprocess::clip_preprocess_canonicalize;
use super::sampling::{guide, repeat, report, to_unit, Draws, SamplerOptions};
use super::unet::{RefMode, UNet, UNetInput, UNetKind, UNetRole};
use super::vae::Vae;
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::nn::device::WeightPrecision;
use crate::nn::trace::Trace;
use std::path::Path;

/// The prompt of the released pipeline (the reference UNet's conditional row; the unconditional one is "").
pub const PROMPT: &str = "high quality, best quality";
/// The scheduler folder of the released checkpoint (zero-terminal-SNR DDIM).
pub const SCHEDULER_DIR: &str = "scheduler-zerosnr";

/// The latent scale the original's decode divides by (hard-coded in `pipeline_canonicalize.py`).
const DECODE_SCALE: f32 = 0.18215;

/// The released settings: 40 steps, guidance 5, eta 0.
pub fn released_options() -> SamplerOptions {
    SamplerOptions {
        steps: 40,
        guidance: 5.0,
        eta: 0.0,
    }
}

/// The canonicalization pipeline's components on the device.
pub struct CanonicalizePipeline {
    reference: UNet,
    unet: UNet,
    vae: Vae,
    clip: ClipVision,
    scheduler: DdimConfig,
    /// `[2, tokens, D]`: the text embeddings of "" and [`PROMPT`].
    text: Vec<f32>,
    text_tokens: usize,
}

/// The reference UNet's context of a canonicalization folder: the text embeddings `[2, 77, D]` of `""` and
/// [`PROMPT`] from its `text_encoder/` and `tokenizer/` (computed once; the text encoder is freed after).
pub fn text_context(gpu: &Gpu, dir: &Path) -> Result<Vec<f32>> {
    check_components(
        dir,
        "canonicalization pipeline",
        &["text_encoder", "tokenizer"],
    )?;
    let tok = super::tokenizer::Tokenizer::load(&dir.join("tokenizer"))?;
    let enc = super::clip_text::ClipText::load(gpu, &dir.join("text_encoder"))?;
    enc.encode_prompts(&tok, &["", PROMPT])
}

impl CanonicalizePipeline {
    /// Loads a canonicalization folder (see [`CanonicalizePipeline::with_text_context`]), computing the
    /// reference UNet's text context with its `text_encoder/` and `tokenizer/` ([`text_context`]).
    pub fn load(gpu: &Gpu, dir: &Path) -> Result<CanonicalizePipeline> {
        CanonicalizePipeline::load_with(gpu, dir, WeightPrecision::Stored)
    }

    /// [`CanonicalizePipeline::load`] with the UNets', VAE's and image encoder's conv and Linear weights
    /// stored in `precision` (the text encoder runs once, in f32).
    pub fn load_with(
        gpu: &Gpu,
        dir: &Path,
        precision: WeightPrecision,
    ) -> Result<CanonicalizePipeline> {
        let text = text_context(gpu, dir)?;
        CanonicalizePipeline::with_text_context_in(gpu, dir, text, precision)
    }

    /// Loads a canonicalization folder (the layout of `StdGEN-canonicalize-1024`: `ref_unet/`, `unet/`,
    /// `vae/`, `image_encoder/`, `scheduler-zerosnr/`) with the reference UNet's context given: `text`
    /// `[2, tokens, D]` (the text embeddings of "" and [`PROMPT`]). Every component checks its keys and
    /// shapes.
    pub fn with_text_context(
        gpu: &Gpu,
        dir: &Path,
        text: Vec<f32>,
    ) -> Result<CanonicalizePipeline> {
        CanonicalizePipeline::with_text_context_in(gpu, dir, text, WeightPrecision::Stored)
    }

    /// [`CanonicalizePipeline::with_text_context`] with the weights stored in `precision`.
    pub fn with_text_context_in(
        gpu: &Gpu,
        dir: &Path,
        text: Vec<f32>,
        precision: WeightPrecision,
    ) -> Result<CanonicalizePipeline> {
        check_components(
            dir,
            "canonicalization pipeline",
            &[
                "ref_unet",
                "unet",
                "vae",
                "image_encoder",
                "scheduler-zerosnr/scheduler_config.json",
            ],
        )?;
        let scheduler =
            DdimConfig::from_file(&dir.join(SCHEDULER_DIR).join("scheduler_config.json"))?;
        let reference =
            UNet::load_with(gpu, &dir.join("ref_unet"), UNetRole::Reference, precision)?;
        let unet = UNet::load_with(gpu, &dir.join("unet"), UNetRole::Full, precision)?;
        if unet.config().kind != UNetKind::Canonical {
            return Err(Error::invalid(format!(
                "{}: the UNet is not a canonicalization UNet (num_views 1)",
                dir.join("unet").display()
            )));
        }
        if reference.config().block_out_channels != unet.config().block_out_channels
            || reference.config().layers_per_block != unet.config().layers_per_block
        {
            return Err(Error::invalid(format!(
                "{}: the reference UNet's blocks differ from the main UNet's",
                dir.display()
            )));
        }
        let d = reference.config().cross_attention_dim;
        if text.is_empty() || text.len() % (2 * d) != 0 {
            return Err(Error::invalid(format!(
                "canonicalization text context: {} values, expected [2, tokens, {d}]",
                text.len()
            )));
        }
        let vae = Vae::load_with(gpu, &dir.join("vae"), precision)?;
        let clip = ClipVision::load_with(gpu, &dir.join("image_encoder"), precision)?;
        if clip.config().projection_dim != unet.config().cross_attention_dim {
            return Err(Error::invalid(format!(
                "{}: the image embedding ({}) does not match the main UNet's cross_attention_dim ({})",
                dir.display(),
                clip.config().projection_dim,
                unet.config().cross_attention_dim
            )));
        }
        Ok(CanonicalizePipeline {
            text_tokens: text.len() / (2 * d),
            text,
            reference,
            unet,
            vae,
            clip,
            scheduler,
        })
    }

    /// Image side multiple: the VAE's downscale times the UNet's.
    pub fn size_multiple(&self) -> usize {
        self.vae.config().downscale() * self.unet.config().downscale()
    }

    /// Device bytes of both UNets' weights.
    pub fn unet_weight_bytes(&self) -> u64 {
        self.unet.weight_bytes() + self.reference.weight_bytes()
    }

    /// Runs the pipeline on `image` (`[1, 3, H, W]` in [0, 1]). The initial latents come from `draws`
    /// (`init_noise`), and the variance noise too when `eta > 0` (`step{k}_variance_noise`).
    /// `progress(done, total)` is called after every step; returning false cancels. With `trace`, records
    /// the golden names (`clip_*`, `vae_moments`, `ref_*`/`unet_*` of the first step, `step{k}_*`,
    /// `step0_ref_dict_*`, `final_latents`, `output_video`). Returns the image `[1, 3, H, W]` in [0, 1].
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self,
        image: &[f32],
        shape: [usize; 4],
        opts: &SamplerOptions,
        draws: &mut Draws<'_>,
        progress: &mut dyn FnMut(usize, usize) -> bool,
        mut trace: Option<&mut Trace>,
    ) -> Result<Vec<f32>> {
        opts.check()?;
        let [n, c, h, w] = shape;
        let m = self.size_multiple();
        if n != 1 || c != 3 || h == 0 || w == 0 || h % m != 0 || w % m != 0 {
            return Err(Error::invalid(format!(
                "canonicalization input image {shape:?}: expected [1, 3, H, W] with H and W positive multiples of {m}"
            )));
        }
        if let Some(i) = image
            .iter()
            .position(|v| !v.is_finite() || !(0.0..=1.0).contains(v))
        {
            return Err(Error::invalid(format!(
                "canonicalization input image: value {} at index {i} is outside [0, 1]",
                image[i]
            )));
        }
        if image.len() != 3 * h * w {
            return Err(Error::invalid(format!(
                "canonicalization input image: {} values for {shape:?}",
                image.len()
            )));
        }
        let mut sched = Ddim::new(self.scheduler.clone())?;
        let timesteps = sched.set_timesteps(opts.steps)?.to_vec();
        let pixels = clip_preprocess_canonicalize(image, shape, self.clip.config().image_size)?;
        if let Some(tr) = trace.as_deref_mut() {
            let s = self.clip.config().image_size;
            tr.record("clip_pixel_values", &[1, 3, s, s], &pixels);
        }
        let embeds = self
            .clip
            .forward(&pixels, 1, trace.as_deref_mut())?
            .image_embeds;
        let p = embeds.len();
        let image_ctx = [vec![0.0; p], embeds].concat();
        let signed: Vec<f32> = image.iter().map(|v| v * 2.0 - 1.0).collect();
        if let Some(tr) = trace.as_deref_mut() {
            tr.record("vae_enc_input", &shape, &signed);
            tr.record("image_embeddings_cfg", &[2, 1, p], &image_ctx);
            tr.record(
                "text_embeddings_cfg",
                &[
                    2,
                    self.text_tokens,
                    self.text.len() / (2 * self.text_tokens),
                ],
                &self.text,
            );
        }
        let enc = self.vae.encode(&signed, shape, trace.as_deref_mut())?;
        let [_, lc, lh, lw] = enc.latent_shape;
        let lat = lc * lh * lw;
        let ref_in = repeat(&enc.latents, 2);
        let mut latents = draws.draw("init_noise", lat)?;
        if let Some(tr) = trace.as_deref_mut() {
            tr.record("init_noise", &[1, lc, 1, lh, lw], &latents);
        }
        let ls5 = [1, lc, 1, lh, lw];
        let total = timesteps.len();
        for (k, &t) in timesteps.iter().enumerate() {
            let first = k == 0;
            let stored = self.reference.forward(
                &UNetInput {
                    sample: &ref_in,
                    shape: [2, lc, lh, lw],
                    timestep: t as f32,
                    context: &self.text,
                    context_len: self.text_tokens,
                    class_labels: None,
                },
                &RefMode::Write,
                if first { trace.as_deref_mut() } else { None },
            )?;
            let sample = repeat(&latents, 2);
            let out = self.unet.forward(
                &UNetInput {
                    sample: &sample,
                    shape: [2, lc, lh, lw],
                    timestep: t as f32,
                    context: &image_ctx,
                    context_len: 1,
                    class_labels: None,
                },
                &RefMode::Read(&stored.reference),
                if first { trace.as_deref_mut() } else { None },
            )?;
            let e = &out.sample;
            let guided = guide(&e[..lat], &e[lat..], opts.guidance);
            let vn = if opts.eta > 0.0 {
                draws.draw(&format!("step{k}_variance_noise"), lat)?
            } else {
                Vec::new()
            };
            let noise = if opts.eta > 0.0 {
                VarianceNoise::Given(&vn)
            } else {
                VarianceNoise::None
            };
            let next = sched.step_cpu(t, opts.eta, &guided, &latents, noise)?;
            if let Some(tr) = trace.as_deref_mut() {
                let pre = format!("step{k}");
                tr.record(format!("{pre}_latents_in"), &ls5, &latents);
                tr.record(format!("{pre}_ref_input"), &[2, lc, 1, lh, lw], &ref_in);
                tr.record(format!("{pre}_unet_input"), &[2, lc, 1, lh, lw], &sample);
                tr.record(format!("{pre}_unet_out"), &[2, lc, lh, lw], e);
                tr.record(format!("{pre}_noise_pred_cfg"), &ls5, &guided);
                if !vn.is_empty() {
                    tr.record(format!("{pre}_variance_noise"), &ls5, &vn);
                }
                tr.record(format!("{pre}_latents_out"), &ls5, &next);
                if first {
                    for (i, r) in stored.reference.iter().enumerate() {
                        tr.record(
                            format!("step0_ref_dict_{i:02}"),
                            &r.shape.clone(),
                            &r.to_vec()?,
                        );
                    }
                }
            }
            latents = next;
            report(progress, k + 1, total)?;
        }
        // The original decodes `latents / 0.18215` (hard-coded), whatever the VAE config says; decode()
        // divides by the config's factor, so scale by the ratio (exactly 1 for the released VAE).
        let ratio = self.vae.config().scaling_factor / DECODE_SCALE;
        let scaled: Vec<f32> = if ratio == 1.0 {
            latents.clone()
        } else {
            latents.iter().map(|v| v * ratio).collect()
        };
        let decoded = self.vae.decode(&scaled, [1, lc, lh, lw], None)?;
        let out = to_unit(&decoded);
        if let Some(tr) = trace {
            tr.record("final_latents", &ls5, &latents);
            tr.record("output_video", &[1, 3, 1, h, w], &out);
        }
        Ok(out)
    }
}
