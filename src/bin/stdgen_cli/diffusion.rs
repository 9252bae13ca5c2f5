//! The diffusion subcommands of the CLI: `trace --stage multiview|canonicalize`, `multiview`,
//! `canonicalize`, and the picture front end of `generate --picture`.

use super::open_gpu;
use std::path::{Path, PathBuf};
use std::time::Instant;
use stdgen::gpu::Gpu;
use stdgen::nn::diffusion::WeightPrecision;
use stdgen::nn::diffusion::{multiview, CanonicalizePipeline, MultiviewPipeline, SamplerOptions};
use stdgen::nn::image::{PixelFormat, PixelView};
use stdgen::pipeline::picture;
use stdgen::pipeline::trace::{trace_diffusion, DiffusionStage, DiffusionTraceOptions};
use stdgen::{Error, Result};

/// The sampler flags shared by the diffusion subcommands.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct Sampler {
    /// Denoising steps (default: the released 40).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Guidance scale (default: the released value of the pipeline).
    #[arg(long)]
    pub guidance: Option<f32>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Store the conv and Linear weights as float16 on the device (half the device memory; sums stay
    /// f32). Default: as the folder stores them (float16 for full-size conversions).
    #[arg(long, conflicts_with = "float32")]
    pub half: bool,
    /// Store the conv and Linear weights as float32 on the device, whatever the folder stores.
    #[arg(long)]
    pub float32: bool,
}

impl Sampler {
    /// The weight storage `--half` / `--float32` ask for.
    pub fn precision(&self) -> WeightPrecision {
        weight_precision(self.half, self.float32)
    }

    /// The options over `released`.
    pub fn over(&self, released: SamplerOptions) -> SamplerOptions {
        SamplerOptions {
            steps: self.steps.unwrap_or(released.steps),
            guidance: self.guidance.unwrap_or(released.guidance),
            eta: released.eta,
        }
    }
}

/// Parses `HxW`.
pub fn parse_size(s: &str) -> Result<[usize; 2]> {
    let bad = || Error::invalid(format!("size '{s}': expected HEIGHTxWIDTH, e.g. 1024x576"));
    let (h, w) = s.split_once('x').ok_or_else(bad)?;
    Ok([
        h.trim().parse().map_err(|_| bad())?,
        w.trim().parse().map_err(|_| bad())?,
    ])
}

/// A picture file as RGBA8 pixels (its alpha is the matte; opaque formats get alpha 255).
pub fn read_picture(path: &Path) -> Result<(Vec<u8>, usize, usize)> {
    let img = image::open(path)
        .map_err(|e| Error::io(path.display(), format!("cannot read the picture: {e}")))?
        .to_rgba8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((img.into_raw(), w, h))
}

fn view(px: &[u8], w: usize, h: usize) -> PixelView<'_> {
    PixelView {
        data: px,
        width: w,
        height: h,
        stride: 4 * w,
        format: PixelFormat::Rgba8,
    }
}

fn steps_printer(what: &'static str) -> impl FnMut(usize, usize) -> bool {
    let t0 = Instant::now();
    move |d, t| {
        eprintln!("{what}: step {d}/{t} ({:.1} s)", t0.elapsed().as_secs_f64());
        true
    }
}

/// `stdgen trace --stage multiview|canonicalize`.
pub fn trace(
    stage: &str,
    model: PathBuf,
    input: PathBuf,
    out: PathBuf,
    guidance: Option<f32>,
    eta: Option<f32>,
    device: Option<String>,
) -> Result<()> {
    let (stage, released) = match stage {
        "multiview" => (DiffusionStage::Multiview, multiview::released_options()),
        "canonicalize" => (
            DiffusionStage::Canonicalize,
            stdgen::nn::diffusion::canonicalize::released_options(),
        ),
        other => {
            return Err(Error::invalid(format!(
                "unknown --stage '{other}' (slrm, multiview or canonicalize)"
            )))
        }
    };
    let gpu = open_gpu(&device)?;
    let text = match stage {
        DiffusionStage::Canonicalize => Some(stdgen::nn::diffusion::canonicalize::text_context(
            &gpu, &model,
        )?),
        DiffusionStage::Multiview => None,
    };
    let t0 = Instant::now();
    let names = trace_diffusion(
        &gpu,
        stage,
        &model,
        &input,
        &out,
        &DiffusionTraceOptions {
            guidance: guidance.unwrap_or(released.guidance),
            eta: eta.unwrap_or(released.eta),
        },
        text,
    )?;
    eprintln!(
        "wrote {} tensors to {} in {:.2} s",
        names.len(),
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `stdgen multiview`.
pub fn multiview(
    model: PathBuf,
    image: PathBuf,
    out: PathBuf,
    size: String,
    levels: String,
    sampler: Sampler,
    device: Option<String>,
) -> Result<()> {
    let size = parse_size(&size)?;
    let levels: Vec<usize> = levels
        .split(',')
        .map(|l| {
            l.trim().parse::<usize>().map_err(|_| {
                Error::invalid(format!("--levels '{levels}': expected indices like 0,1,2"))
            })
        })
        .collect::<Result<_>>()?;
    let opts = sampler.over(multiview::released_options());
    opts.check()?;
    let (px, w, h) = read_picture(&image)?;
    let gpu = open_gpu(&device)?;
    let t0 = Instant::now();
    let pipe = MultiviewPipeline::load_with(&gpu, &model, sampler.precision())?;
    picture::check_size("multi-view", size, pipe.size_multiple())?;
    eprintln!(
        "loaded {} in {:.1} s (UNet weights {:.1} MiB)",
        model.display(),
        t0.elapsed().as_secs_f64(),
        pipe.unet_weight_bytes() as f64 / (1 << 20) as f64
    );
    let rgb = stdgen::nn::image::composite_on_white(&view(&px, w, h))?;
    let input = picture::multiview_input(&rgb, [h, w], size)?;
    let mut draws = stdgen::nn::diffusion::Draws::Seeded(
        stdgen::nn::diffusion::GaussianNoise::new(picture::multiview_seed(sampler.seed)),
    );
    let out_levels = pipe.run(
        &input,
        [1, 3, size[0], size[1]],
        None,
        &levels,
        &opts,
        &mut draws,
        &mut steps_printer("multiview"),
        None,
    )?;
    gpu.check_validation()?;
    for l in &out_levels {
        picture::write_level(&out, l, pipe.views(), size)?;
    }
    eprintln!(
        "wrote {} level(s) of {} normal + {} colour views to {} in {:.1} s (peak device memory {:.1} MiB)",
        out_levels.len(),
        pipe.views(),
        pipe.views(),
        out.display(),
        t0.elapsed().as_secs_f64(),
        gpu.memory().peak() as f64 / (1 << 20) as f64
    );
    Ok(())
}

/// `stdgen canonicalize`.
pub fn canonicalize(
    model: PathBuf,
    image: PathBuf,
    out: PathBuf,
    size: String,
    sampler: Sampler,
    device: Option<String>,
) -> Result<()> {
    let size = parse_size(&size)?;
    let opts = sampler.over(stdgen::nn::diffusion::canonicalize::released_options());
    opts.check()?;
    let (px, w, h) = read_picture(&image)?;
    let gpu = open_gpu(&device)?;
    let t0 = Instant::now();
    let pipe = CanonicalizePipeline::load_with(&gpu, &model, sampler.precision())?;
    picture::check_size("canonicalization", size, pipe.size_multiple())?;
    let input = picture::canonicalize_input(&view(&px, w, h), size)?;
    let mut draws = stdgen::nn::diffusion::Draws::Seeded(
        stdgen::nn::diffusion::GaussianNoise::new(sampler.seed),
    );
    let apose = pipe.run(
        &input,
        [1, 3, size[0], size[1]],
        &opts,
        &mut draws,
        &mut steps_printer("canonicalize"),
        None,
    )?;
    gpu.check_validation()?;
    picture::write_png(&out, &apose, size)?;
    eprintln!(
        "wrote the A-pose image {}x{} to {} in {:.1} s (peak device memory {:.1} MiB)",
        size[0],
        size[1],
        out.display(),
        t0.elapsed().as_secs_f64(),
        gpu.memory().peak() as f64 / (1 << 20) as f64
    );
    Ok(())
}

/// The picture flags of `generate`.
#[derive(Debug, Clone, clap::Args)]
pub struct PictureArgs {
    /// A picture of the character (PNG/JPEG; alpha is the matte): runs canonicalization and multi-view
    /// generation before the S-LRM (--model). Needs --multiview-model, and --canonicalize-model unless
    /// --skip-canonicalize.
    #[arg(long)]
    pub picture: Option<PathBuf>,
    /// The canonicalization pipeline folder (StdGEN-canonicalize layout).
    #[arg(long)]
    pub canonicalize_model: Option<PathBuf>,
    /// The multi-view pipeline folder (StdGEN-multiview layout with prompt_embeds.safetensors).
    #[arg(long)]
    pub multiview_model: Option<PathBuf>,
    /// The picture is already an A-pose front image: skip canonicalization.
    #[arg(long)]
    pub skip_canonicalize: bool,
    /// Canonicalization image size HxW.
    #[arg(long, default_value = "1024x640")]
    pub canonicalize_size: String,
    /// Multi-view image size HxW.
    #[arg(long, default_value = "1024x576")]
    pub multiview_size: String,
    /// Write the A-pose image and the six views (level0/...) to this folder.
    #[arg(long)]
    pub stages_out: Option<PathBuf>,
    /// Sampler settings of both pipelines.
    #[command(flatten)]
    pub sampler: Sampler,
}

/// The S-LRM input views `[6, 3, size, size]` from `--picture`: each pipeline is loaded, run and freed in
/// turn, so only one is on the device at a time.
pub fn picture_views(gpu: &Gpu, p: &PictureArgs, path: &Path, size: usize) -> Result<Vec<f32>> {
    let mv_dir = p
        .multiview_model
        .as_ref()
        .ok_or_else(|| Error::invalid("--picture needs --multiview-model"))?;
    if p.canonicalize_model.is_none() && !p.skip_canonicalize {
        return Err(Error::invalid(
            "--picture needs --canonicalize-model (or --skip-canonicalize for a picture already in A-pose)",
        ));
    }
    let opts = picture::PictureOptions {
        canonicalize: p
            .sampler
            .over(stdgen::nn::diffusion::canonicalize::released_options()),
        multiview: p.sampler.over(multiview::released_options()),
        seed: p.sampler.seed,
        canonicalize_size: parse_size(&p.canonicalize_size)?,
        multiview_size: parse_size(&p.multiview_size)?,
    };
    opts.canonicalize.check()?;
    opts.multiview.check()?;
    let (px, w, h) = read_picture(path)?;
    let pv = view(&px, w, h);
    let t0 = Instant::now();
    let mut progress = |stage: usize, d: usize, t: usize| {
        eprintln!(
            "{}: step {d}/{t} ({:.1} s)",
            ["canonicalize", "multiview"][stage.min(1)],
            t0.elapsed().as_secs_f64()
        );
        true
    };
    // Canonicalization first, freed before the multi-view pipeline loads.
    let apose = match (&p.canonicalize_model, p.skip_canonicalize) {
        (Some(dir), false) => {
            let c = CanonicalizePipeline::load_with(gpu, dir, p.sampler.precision())?;
            picture::check_size(
                "canonicalization",
                opts.canonicalize_size,
                c.size_multiple(),
            )?;
            let stages = picture::canonicalize_only(&c, &pv, &opts, &mut progress)?;
            Some(stages)
        }
        _ => None,
    };
    let mv = MultiviewPipeline::load_with(gpu, mv_dir, p.sampler.precision())?;
    let stages = picture::multiview_only(&mv, apose, &pv, &opts, &mut progress)?;
    if let Some(dir) = &p.stages_out {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir.display(), e))?;
        picture::write_png(&dir.join("apose.png"), &stages.apose, stages.apose_size)?;
        let level = multiview::LevelOutput {
            level: 0,
            latents: Vec::new(),
            images: stages.views.clone(),
            pose: Vec::new(),
        };
        picture::write_level(dir, &level, mv.views(), stages.views_size)?;
    }
    picture::slrm_views(&stages.views, mv.views(), stages.views_size, size)
}

/// The device storage `--half` (float16) or `--float32` asks for; neither: as the file stores them.
pub fn weight_precision(half: bool, float32: bool) -> WeightPrecision {
    match (half, float32) {
        (true, _) => WeightPrecision::F16,
        (false, true) => WeightPrecision::F32,
        (false, false) => WeightPrecision::Stored,
    }
}

/// `stdgen convert --stage multiview|canonicalize`.
pub fn convert(
    stage: &str,
    input: PathBuf,
    output: PathBuf,
    precision: stdgen::nn::diffusion::convert::ConvertPrecision,
    prompt_embeds: Option<PathBuf>,
) -> Result<()> {
    use stdgen::nn::diffusion::convert::{convert_pipeline, PipelineConvertOptions, PipelineStage};
    let stage = match stage {
        "multiview" => PipelineStage::Multiview,
        "canonicalize" => PipelineStage::Canonicalize,
        other => {
            return Err(Error::invalid(format!(
                "unknown --stage '{other}' (slrm, multiview or canonicalize)"
            )))
        }
    };
    let t0 = Instant::now();
    let report = convert_pipeline(
        stage,
        &input,
        &output,
        &PipelineConvertOptions {
            precision,
            prompt_embeds,
        },
    )?;
    for r in &report.components {
        eprintln!(
            "{:<18} {:>6} tensors {:>12} parameters",
            r.name, r.tensors, r.parameters
        );
    }
    eprintln!(
        "wrote {} ({}) in {:.1} s",
        output.display(),
        if report.half { "float16" } else { "float32" },
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
