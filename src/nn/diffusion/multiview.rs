//! StdGEN's multi-view pipeline (`multiview/pipeline_multiclass.py`, an unCLIP image-to-image pipeline) on the
//! GPU: one A-pose image in, six views x (normal, colour) out per decomposition level.
//!
//! As the original runs it (see `golden/mv_tiny/README.md`):
//! - The condition image (`[1, 3, H, W]` in [-1, 1]) stands for 12 rows: the normal branch's six views,
//!   then the colour branch's. Its CLIP image embedding (kornia align-corners bicubic preprocessing) and its
//!   VAE latents (`mode() * scaling_factor`) are computed once and repeated.
//! - Random draws, all from one generator, in this order: one image-embedding noise `[12, P]` per level,
//!   the initial latents `[12, 4, h, w]`, then one DDIM variance noise `[12, 4, h, w]` per step per level.
//! - Per level: the embeddings are noised as unCLIP does at noise level 0 (`z = (e - mean) / std`,
//!   `z = sqrt(ac[0]) z + sqrt(1 - ac[0]) n`, `e = z std + mean`, `ac` from the image-noising scheduler),
//!   `class_labels = cat(e, one_hot(level, 4).repeat_interleave)`; every level starts from the same initial
//!   latents.
//! - Each step runs the UNet on 24 rows `[normal uncond, normal cond, colour uncond, colour cond]`: latents
//!   `cat([n, n, c, c])` next to the image latents `[0, lat, 0, lat]` on channels, context
//!   `[np, np, cp, cp]` (the fixed prompt embeddings), class labels `[0, e_n, 0, e_c]`; guidance
//!   `cat(nu + g (nc - nu), cu + g (cc - cu))`; then the DDIM step with the configured eta.
//! - The 24 rows are two independent halves: joint attention pairs normal row i with colour row i of the
//!   same condition, row-wise attention stays within one group of six views, and each pose object is one
//!   condition's twelve rows. So the UNet runs twice on 12 rows (`[normal uncond, colour uncond]`, then
//!   `[normal cond, colour cond]`), with the same per-row sums as the 24-row call and half its activation
//!   memory; a traced call runs the 24 rows at once, so its intermediates have the original's shapes.
//! - The decoded images are `clamp(decode(latents) / 2 + 0.5, 0, 1)`.

use super::clip::ClipVision;
use super::ddim::{Ddim, DdimConfig, VarianceNoise};
use super::preprocess::clip_preprocess_multiview;
use super::sampling::{guide, repeat, report, to_unit, Draws, SamplerOptions};
use super::unet::{RefMode, UNet, UNetInput, UNetKind, UNetOutput, UNetRole};
use super::vae::Vae;
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::nn::device::WeightPrecision;
use crate::nn::trace::Trace;
use crate::nn::weights::TensorFile;
use serde_json::Value;
use std::path::Path;

/// The stdgen file beside the diffusers folders that holds the fixed prompt embeddings of the released
/// pipeline (`multiview/fixed_prompt_embeds_6view/{normal,clr}_embeds.pt` in the StdGEN repository).
pub const PROMPT_FILE: &str = "prompt_embeds.safetensors";
/// Key of the normal branch's prompt embeddings `[views, 77, D]` in [`PROMPT_FILE`].
pub const NORMAL_KEY: &str = "normal_embeds";
/// Key of the colour branch's prompt embeddings `[views, 77, D]` in [`PROMPT_FILE`].
pub const COLOR_KEY: &str = "clr_embeds";
/// One-hot classes of the level embedding (`one_hot(level, 4)`).
pub const LEVEL_CLASSES: usize = 4;

/// The released settings: 40 steps, guidance 3, eta 1, levels 0..3.
pub fn released_options() -> SamplerOptions {
    SamplerOptions {
        steps: 40,
        guidance: 3.0,
        eta: 1.0,
    }
}

/// One level's result.
pub struct LevelOutput {
    /// The level (the class one-hot index).
    pub level: usize,
    /// Final latents `[2 * views, 4, h, w]` (normal views, then colour views).
    pub latents: Vec<f32>,
    /// Decoded images `[2 * views, 3, H, W]` in [0, 1] (normal views, then colour views).
    pub images: Vec<f32>,
    /// The pose prediction of the last step `[2, 2]` (uncond, cond) x (elevation, focal).
    pub pose: Vec<f32>,
}

/// The multi-view pipeline's components on the device.
pub struct MultiviewPipeline {
    unet: UNet,
    vae: Vae,
    clip: ClipVision,
    mean: Vec<f32>,
    std: Vec<f32>,
    scheduler: DdimConfig,
    noising_ac0: f32,
    prompts: Option<Vec<f32>>,
}

/// Reads a DDPM config (`image_noising_scheduler/scheduler_config.json`) for its schedule only: the keys
/// a DDIM config shares are parsed by the DDIM parser (same beta schedules); `variance_type` is DDPM's own.
fn noising_alphas_cumprod(path: &Path) -> Result<Vec<f32>> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(&shown, e))?;
    let mut v: Value = serde_json::from_str(&text)
        .map_err(|e| Error::format(format!("{shown}: not valid JSON: {e}")))?;
    let Value::Object(m) = &mut v else {
        return Err(Error::format(format!("{shown}: expected a JSON object")));
    };
    if m.get("_class_name").and_then(Value::as_str) != Some("DDPMScheduler") {
        return Err(Error::format(format!(
            "{shown}: _class_name = {}: expected DDPMScheduler",
            m.get("_class_name").unwrap_or(&Value::Null)
        )));
    }
    m.remove("variance_type");
    m.insert("_class_name".into(), Value::String("DDIMScheduler".into()));
    let cfg = DdimConfig::from_json(&v.to_string())
        .map_err(|e| Error::format(format!("{shown}: {}", e.message())))?;
    Ok(Ddim::new(cfg)?.alphas_cumprod().to_vec())
}

/// Checks that `dir` holds the component folders `names`, naming the first missing one.
pub(crate) fn check_components(dir: &Path, what: &str, names: &[&str]) -> Result<()> {
    if !dir.is_dir() {
        return Err(Error::invalid(format!(
            "{what} folder {} does not exist or is not a folder",
            dir.display()
        )));
    }
    for n in names {
        if !dir.join(n).exists() {
            return Err(Error::invalid(format!(
                "{what} folder {}: missing component {n}",
                dir.display()
            )));
        }
    }
    Ok(())
}

impl MultiviewPipeline {
    /// Loads a multi-view pipeline folder (the diffusers layout of `StdGEN-multiview-1024`: `unet/`,
    /// `vae/`, `image_encoder/`, `image_normalizer/`, `scheduler/`, `image_noising_scheduler/`; plus
    /// [`PROMPT_FILE`] when present). Every component checks its keys and shapes; weights are stored on
    /// the device as the folder stores them ([`WeightPrecision::Stored`]).
    pub fn load(gpu: &Gpu, dir: &Path) -> Result<MultiviewPipeline> {
        MultiviewPipeline::load_with(gpu, dir, WeightPrecision::Stored)
    }

    /// [`MultiviewPipeline::load`] with the UNet's, VAE's and image encoder's conv and Linear weights
    /// stored in `precision`.
    pub fn load_with(
        gpu: &Gpu,
        dir: &Path,
        precision: WeightPrecision,
    ) -> Result<MultiviewPipeline> {
        check_components(
            dir,
            "multi-view pipeline",
            &[
                "unet",
                "vae",
                "image_encoder",
                "image_normalizer",
                "scheduler/scheduler_config.json",
                "image_noising_scheduler/scheduler_config.json",
            ],
        )?;
        let scheduler = DdimConfig::from_file(&dir.join("scheduler/scheduler_config.json"))?;
        let noising =
            noising_alphas_cumprod(&dir.join("image_noising_scheduler/scheduler_config.json"))?;
        let unet = UNet::load_with(gpu, &dir.join("unet"), UNetRole::Full, precision)?;
        if unet.config().kind != UNetKind::Multiview {
            return Err(Error::invalid(format!(
                "{}: the UNet is not a multi-view UNet (selfattn_block self_rowwise)",
                dir.join("unet").display()
            )));
        }
        let vae = Vae::load_with(gpu, &dir.join("vae"), precision)?;
        let clip = ClipVision::load_with(gpu, &dir.join("image_encoder"), precision)?;
        let p = clip.config().projection_dim;
        let norm_path = dir.join("image_normalizer").join(super::vae::WEIGHTS_FILE);
        let nf = TensorFile::open(&norm_path)?;
        let mut mean_std = Vec::new();
        for key in ["mean", "std"] {
            let shape = nf.shape(key)?;
            if shape != [1, p] {
                return Err(Error::WeightMismatch(format!(
                    "{}: {key} is {shape:?}, expected [1, {p}] (the image encoder's projection_dim)",
                    norm_path.display()
                )));
            }
            let v = nf.f32(key)?.into_owned();
            if let Some(i) = v
                .iter()
                .position(|x| !x.is_finite() || (key == "std" && *x == 0.0))
            {
                return Err(Error::WeightMismatch(format!(
                    "{}: {key} holds {} at index {i}",
                    norm_path.display(),
                    v[i]
                )));
            }
            mean_std.push(v);
        }
        let std = mean_std.pop().unwrap_or_default();
        let mean = mean_std.pop().unwrap_or_default();
        let ucfg = unet.config();
        let class_in = ucfg.class_input.unwrap_or(0);
        if class_in <= p || (class_in - p) % LEVEL_CLASSES != 0 {
            return Err(Error::invalid(format!(
                "{}: projection_class_embeddings_input_dim {class_in} is not the image embedding ({p}) plus a \
                 {LEVEL_CLASSES}-class one-hot block",
                dir.join("unet").display()
            )));
        }
        let prompt_path = dir.join(PROMPT_FILE);
        let prompts = if prompt_path.is_file() {
            let f = TensorFile::open(&prompt_path)?;
            let want = [ucfg.num_views, 77, ucfg.cross_attention_dim];
            let mut all = Vec::new();
            for key in [NORMAL_KEY, COLOR_KEY] {
                let shape = f.shape(key)?;
                if shape.len() != 3 || shape[0] != want[0] || shape[2] != want[2] {
                    return Err(Error::WeightMismatch(format!(
                        "{}: {key} is {shape:?}, expected [{}, tokens, {}]",
                        prompt_path.display(),
                        want[0],
                        want[2]
                    )));
                }
                all.extend_from_slice(&f.f32(key)?);
            }
            Some(all)
        } else {
            None
        };
        Ok(MultiviewPipeline {
            noising_ac0: noising.first().copied().unwrap_or(1.0),
            unet,
            vae,
            clip,
            mean,
            std,
            scheduler,
            prompts,
        })
    }

    /// Views per branch.
    pub fn views(&self) -> usize {
        self.unet.config().num_views
    }

    /// Image side multiple: the VAE's downscale times the UNet's.
    pub fn size_multiple(&self) -> usize {
        self.vae.config().downscale() * self.unet.config().downscale()
    }

    /// Device bytes of the components' weights (the UNet's).
    pub fn unet_weight_bytes(&self) -> u64 {
        self.unet.weight_bytes()
    }

    /// Whether the folder carried its prompt embeddings.
    pub fn has_prompts(&self) -> bool {
        self.prompts.is_some()
    }

    /// Runs the pipeline on `image` (`[1, 3, H, W]` in [-1, 1]) for `levels`. `prompts` (normal views then
    /// colour views, `[2 * views, L, D]`) overrides the folder's. `progress(done, total)` is called after
    /// every denoising step; returning false cancels. With `trace`, records every intermediate under the
    /// golden names (`clip_*`, `vae_enc_*`, `pipe_*`, and the first UNet call's `unet_*`).
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self,
        image: &[f32],
        shape: [usize; 4],
        prompts: Option<&[f32]>,
        levels: &[usize],
        opts: &SamplerOptions,
        draws: &mut Draws<'_>,
        progress: &mut dyn FnMut(usize, usize) -> bool,
        mut trace: Option<&mut Trace>,
    ) -> Result<Vec<LevelOutput>> {
        opts.check()?;
        let ucfg = self.unet.config();
        let v = ucfg.num_views;
        let rows = 2 * v;
        let [n, c, h, w] = shape;
        let m = self.size_multiple();
        if n != 1 || c != 3 || h == 0 || w == 0 || h % m != 0 || w % m != 0 {
            return Err(Error::invalid(format!(
                "multi-view input image {shape:?}: expected [1, 3, H, W] with H and W positive multiples of {m}"
            )));
        }
        if levels.is_empty() || levels.iter().any(|&l| l >= LEVEL_CLASSES) {
            return Err(Error::invalid(format!(
                "levels {levels:?}: expected 1 to {LEVEL_CLASSES} levels, each below {LEVEL_CLASSES}"
            )));
        }
        let prompts = match (prompts, &self.prompts) {
            (Some(p), _) => p,
            (None, Some(p)) => p.as_slice(),
            (None, None) => {
                return Err(Error::invalid(format!(
                    "the multi-view pipeline needs its fixed prompt embeddings: the model folder has no \
                     {PROMPT_FILE} (stdgen convert --stage multiview --prompt-embeds DIR writes it)"
                )))
            }
        };
        let d = ucfg.cross_attention_dim;
        if prompts.is_empty() || prompts.len() % (rows * d) != 0 {
            return Err(Error::invalid(format!(
                "prompt embeddings: {} values, expected [{rows}, tokens, {d}]",
                prompts.len()
            )));
        }
        let tokens = prompts.len() / (rows * d);
        let mut sched = Ddim::new(self.scheduler.clone())?;
        let timesteps = sched.set_timesteps(opts.steps)?.to_vec();
        // Condition: CLIP image embedding and VAE latents of the one image.
        let pixels = clip_preprocess_multiview(image, shape, self.clip.config().image_size)?;
        if let Some(tr) = trace.as_deref_mut() {
            let s = self.clip.config().image_size;
            tr.record("clip_pixel_values", &[1, 3, s, s], &pixels);
        }
        let embeds = self
            .clip
            .forward(&pixels, 1, trace.as_deref_mut())?
            .image_embeds;
        let p = embeds.len();
        let enc = self.vae.encode(image, shape, trace.as_deref_mut())?;
        let [_, lc, lh, lw] = enc.latent_shape;
        let lat_row = lc * lh * lw;
        // Image latents [0, lat x views, 0, lat x views] as channels 4.. of the UNet input.
        let zeros = vec![0.0; v * lat_row];
        let lat_v = repeat(&enc.latents, v);
        let image_latents = [&zeros[..], &lat_v, &zeros, &lat_v].concat();
        let context = {
            let (np, cp) = prompts.split_at(v * tokens * d);
            [np, np, cp, cp].concat()
        };
        if let Some(tr) = trace.as_deref_mut() {
            tr.record("pipe_clip_image_embeds", &[rows, p], &repeat(&embeds, rows));
            tr.record(
                "pipe_image_latents_cfg",
                &[2 * rows, lc, lh, lw],
                &image_latents,
            );
        }
        // Draws in the original's order: the level noises, then the initial latents.
        let level_noise = levels
            .iter()
            .map(|l| draws.draw(&format!("pipe_level{l}_image_embeds_noise"), rows * p))
            .collect::<Result<Vec<_>>>()?;
        let init = draws.draw("pipe_init_noise", rows * lat_row)?;
        if let Some(tr) = trace.as_deref_mut() {
            tr.record("pipe_init_noise", &[rows, lc, lh, lw], &init);
        }
        let class_in = ucfg.class_input.unwrap_or(0);
        let block = (class_in - p) / LEVEL_CLASSES;
        let (sa, sb) = (self.noising_ac0.sqrt(), (1.0 - self.noising_ac0).sqrt());
        let total = levels.len() * timesteps.len();
        let mut done = 0;
        let mut out = Vec::new();
        for (li, &level) in levels.iter().enumerate() {
            let noise = &level_noise[li];
            let mut labels = vec![0.0f32; rows * class_in];
            for r in 0..rows {
                for k in 0..p {
                    let z = (embeds[k] - self.mean[k]) / self.std[k];
                    let z = sa * z + sb * noise[r * p + k];
                    labels[r * class_in + k] = z * self.std[k] + self.mean[k];
                }
                for k in level * block..(level + 1) * block {
                    labels[r * class_in + p + k] = 1.0;
                }
            }
            let zero_labels = vec![0.0; v * class_in];
            let (ln, lcl) = labels.split_at(v * class_in);
            let class_cfg = [&zero_labels[..], ln, &zero_labels, lcl].concat();
            if let Some(tr) = trace.as_deref_mut() {
                tr.record(
                    format!("pipe_level{level}_image_embeds_noise"),
                    &[rows, p],
                    noise,
                );
                tr.record(
                    format!("pipe_level{level}_class_labels"),
                    &[2 * rows, class_in],
                    &class_cfg,
                );
            }
            let mut latents = init.clone();
            let mut pose = Vec::new();
            for (k, &t) in timesteps.iter().enumerate() {
                let pre = format!("pipe_level{level}_step{k}");
                let (ln_, lc_) = latents.split_at(v * lat_row);
                let lat_cfg = [ln_, ln_, lc_, lc_].concat();
                // cat([latents, image latents], dim=1) per row.
                let mut sample = Vec::with_capacity(2 * lat_cfg.len());
                for r in 0..2 * rows {
                    sample.extend_from_slice(&lat_cfg[r * lat_row..(r + 1) * lat_row]);
                    sample.extend_from_slice(&image_latents[r * lat_row..(r + 1) * lat_row]);
                }
                let first = li == 0 && k == 0;
                let unet_out = self.unet_cfg(
                    &UNetInput {
                        sample: &sample,
                        shape: [2 * rows, 2 * lc, lh, lw],
                        timestep: t as f32,
                        context: &context,
                        context_len: tokens,
                        class_labels: Some(&class_cfg),
                    },
                    if first { trace.as_deref_mut() } else { None },
                )?;
                let e = &unet_out.sample;
                let q = v * lat_row;
                let guided = [
                    guide(&e[..q], &e[q..2 * q], opts.guidance),
                    guide(&e[2 * q..3 * q], &e[3 * q..], opts.guidance),
                ]
                .concat();
                let vn = if opts.eta > 0.0 {
                    draws.draw(&format!("{pre}_variance_noise"), rows * lat_row)?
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
                    let ls = [rows, lc, lh, lw];
                    tr.record(format!("{pre}_latents_in"), &ls, &latents);
                    tr.record(
                        format!("{pre}_unet_input"),
                        &[2 * rows, 2 * lc, lh, lw],
                        &sample,
                    );
                    tr.record(format!("{pre}_unet_out"), &[2 * rows, lc, lh, lw], e);
                    tr.record(format!("{pre}_noise_pred_cfg"), &ls, &guided);
                    tr.record(
                        format!("{pre}_pose_pred"),
                        &[unet_out.pose.len() / 2, 2],
                        &unet_out.pose,
                    );
                    if !vn.is_empty() {
                        tr.record(format!("{pre}_variance_noise"), &ls, &vn);
                    }
                    tr.record(format!("{pre}_latents_out"), &ls, &next);
                }
                latents = next;
                pose = unet_out.pose;
                done += 1;
                report(progress, done, total)?;
            }
            let decoded = self.vae.decode(&latents, [rows, lc, lh, lw], None)?;
            let images = to_unit(&decoded);
            if let Some(tr) = trace.as_deref_mut() {
                let sf = self.vae.config().scaling_factor;
                let ls = [rows, lc, lh, lw];
                tr.record(format!("pipe_level{level}_final_latents"), &ls, &latents);
                let unscaled: Vec<f32> = latents.iter().map(|x| x / sf).collect();
                tr.record(
                    format!("pipe_level{level}_vae_decode_input"),
                    &ls,
                    &unscaled,
                );
                tr.record(
                    format!("pipe_level{level}_images"),
                    &[rows, 3, h, w],
                    &images,
                );
            }
            out.push(LevelOutput {
                level,
                latents,
                images,
                pose,
            });
        }
        Ok(out)
    }

    /// The UNet on the 24 classifier-free-guidance rows `input` (groups of `num_views` rows: normal
    /// uncond, normal cond, colour uncond, colour cond), as two independent 12-row calls (see the module
    /// docs) whose outputs are put back in the 24-row order; with `trace`, one 24-row call.
    fn unet_cfg(&self, input: &UNetInput<'_>, trace: Option<&mut Trace>) -> Result<UNetOutput> {
        if trace.is_some() {
            return self.unet.forward(input, &RefMode::None, trace);
        }
        let v = self.unet.config().num_views;
        let [n, c, h, w] = input.shape;
        let out_rows = self.unet.config().out_channels * h * w;
        if n != 4 * v {
            return Err(Error::internal(format!(
                "the guidance batch has {n} rows, expected 4 x {v} views"
            )));
        }
        // Rows of groups `a` and `b` of a per-row array of `len` values per row.
        let pick = |x: &[f32], len: usize, a: usize, b: usize| {
            [
                &x[a * v * len..(a + 1) * v * len],
                &x[b * v * len..(b + 1) * v * len],
            ]
            .concat()
        };
        let class_len = input.class_labels.map_or(0, |l| l.len() / n.max(1));
        let context_len = input.context.len() / n.max(1);
        let mut halves = Vec::with_capacity(2);
        // Uncond: groups 0 and 2; cond: groups 1 and 3.
        for (a, b) in [(0, 2), (1, 3)] {
            let sample = pick(input.sample, c * h * w, a, b);
            let context = pick(input.context, context_len, a, b);
            let class = input.class_labels.map(|l| pick(l, class_len, a, b));
            halves.push(self.unet.forward(
                &UNetInput {
                    sample: &sample,
                    shape: [2 * v, c, h, w],
                    class_labels: class.as_deref(),
                    context: &context,
                    ..*input
                },
                &RefMode::None,
                None,
            )?);
        }
        let q = v * out_rows;
        let (u, co) = (&halves[0].sample, &halves[1].sample);
        Ok(UNetOutput {
            sample: [&u[..q], &co[..q], &u[q..], &co[q..]].concat(),
            pose: [&halves[0].pose[..], &halves[1].pose[..]].concat(),
            reference: Vec::new(),
        })
    }
}
