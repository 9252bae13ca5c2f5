//! `stdgen convert --stage multiview|canonicalize`: a released diffusers checkpoint folder (safetensors or
//! `torch.save` `.bin` per component) into a stdgen pipeline folder the loaders read directly: the same
//! layout, each component's `config.json` checked and copied, its weights checked key by key and shape by
//! shape against the layout its config implies and written as safetensors (float16 for full-size pipelines, see [`ConvertPrecision`]), the
//! scheduler configs parsed and copied, the tokenizer copied, and for the multi-view pipeline the fixed
//! prompt embeddings (`normal_embeds.pt`, `clr_embeds.pt` of the StdGEN repository) as
//! `prompt_embeds.safetensors`. `.bin` records are read to their end, so each record's CRC-32 is checked.
//!
//! The output is assembled in a temporary sibling folder and renamed into place at the end: on any error
//! nothing is written.

use super::clip::ClipConfig;
use super::clip_text::ClipTextConfig;
use super::multiview::{COLOR_KEY, NORMAL_KEY, PROMPT_FILE};
use super::unet_config::{UNetConfig, UNetKind};
use super::vae::VaeConfig;
use super::DdimConfig;
use crate::error::{Error, Result};
use crate::nn::pth::{PthCheckpoint, PthTensor};
use crate::nn::weights::{check_layout_lists, TensorFile};
use safetensors::tensor::{Dtype, View};
use std::borrow::Cow;
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Which pipeline folder to convert.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PipelineStage {
    /// `StdGEN-multiview-1024`.
    Multiview,
    /// `StdGEN-canonicalize-1024`.
    Canonicalize,
}

/// How a pipeline conversion stores the weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ConvertPrecision {
    /// float16 for full-size pipelines (UNet parameters at least [`FULL_SIZE_PARAMETERS`]: the released
    /// multi-view UNet has 948 M, the canonicalization UNets 869 M + 867 M), so they fit consumer GPUs;
    /// float32 for small ones (the tests' tiny pipelines), whose sizes don't matter.
    #[default]
    Auto,
    /// float32 whatever the size (`--float32`).
    Float32,
    /// float16 whatever the size (`--half`).
    Float16,
}

/// From this many UNet parameters on, [`ConvertPrecision::Auto`] stores float16.
pub const FULL_SIZE_PARAMETERS: usize = 100_000_000;

impl ConvertPrecision {
    /// Whether a pipeline whose UNets hold `unet_parameters` is stored as float16.
    pub fn half_for(self, unet_parameters: usize) -> bool {
        match self {
            ConvertPrecision::Auto => unet_parameters >= FULL_SIZE_PARAMETERS,
            ConvertPrecision::Float32 => false,
            ConvertPrecision::Float16 => true,
        }
    }
}

/// Options of a pipeline conversion.
#[derive(Debug, Clone, Default)]
pub struct PipelineConvertOptions {
    /// The storage of every float tensor (the image normaliser's mean and std stay float32).
    pub precision: ConvertPrecision,
    /// Multi-view: the folder holding `normal_embeds.pt` and `clr_embeds.pt` (the StdGEN repository's
    /// `multiview/fixed_prompt_embeds_6view`); without it the input's `prompt_embeds.safetensors` is used
    /// when present.
    pub prompt_embeds: Option<PathBuf>,
}

/// What a pipeline conversion wrote.
#[derive(Debug, Clone)]
pub struct PipelineReport {
    /// Each component's tensors and parameters, in the order written.
    pub components: Vec<ComponentReport>,
    /// Whether the weights were stored as float16 (see [`ConvertPrecision`]).
    pub half: bool,
}

/// What one component's conversion wrote.
#[derive(Debug, Clone)]
pub struct ComponentReport {
    /// Component folder name.
    pub name: String,
    /// Tensors written.
    pub tensors: usize,
    /// Parameters written.
    pub parameters: usize,
}

/// A tensor source: a safetensors file or a `torch.save` zip.
enum Source {
    St(TensorFile),
    Pth(PthCheckpoint),
}

impl Source {
    /// Opens the component's weights: `<stem>.safetensors` if present, else `<stem>.bin`.
    fn open(dir: &Path, stem: &str) -> Result<(Source, PathBuf)> {
        let st = dir.join(format!("{stem}.safetensors"));
        if st.is_file() {
            return Ok((Source::St(TensorFile::open(&st)?), st));
        }
        // transformers names its torch.save copy pytorch_model.bin; diffusers keeps the stem.
        let bin_name = if stem == "model" {
            "pytorch_model.bin".to_string()
        } else {
            format!("{stem}.bin")
        };
        let bin = dir.join(&bin_name);
        if bin.is_file() {
            return Ok((Source::Pth(PthCheckpoint::open(&bin)?), bin));
        }
        Err(Error::invalid(format!(
            "{}: no {stem}.safetensors or {bin_name}",
            dir.display()
        )))
    }

    fn layout(&self) -> Vec<(String, Vec<usize>)> {
        match self {
            Source::St(f) => f.layout().into_iter().collect(),
            Source::Pth(p) => p
                .tensors()
                .iter()
                .map(|t| (t.name.clone(), t.shape.clone()))
                .collect(),
        }
    }

    fn values(&self, name: &str) -> Result<Vec<f32>> {
        match self {
            Source::St(f) => Ok(f.f32(name)?.into_owned()),
            Source::Pth(p) => {
                let t: &PthTensor = p.tensor(name).ok_or_else(|| {
                    Error::WeightMismatch(format!("tensor {name} is not in the checkpoint"))
                })?;
                p.read_f32(t)
            }
        }
    }
}

/// One output tensor, read and converted while the file is written.
struct Lazy<'a> {
    src: &'a Source,
    name: String,
    shape: Vec<usize>,
    half: bool,
    error: &'a RefCell<Option<Error>>,
}

impl Lazy<'_> {
    fn bytes(&self) -> Result<Vec<u8>> {
        let v = self.src.values(&self.name)?;
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(Error::WeightMismatch(format!(
                "tensor {} holds {} at index {i}",
                self.name, v[i]
            )));
        }
        if self.half {
            if let Some(i) = v.iter().position(|x| x.abs() > 65504.0) {
                return Err(Error::WeightMismatch(format!(
                    "tensor {} holds {} at index {i}, beyond the float16 range (convert with --float32)",
                    self.name, v[i]
                )));
            }
            Ok(v.iter()
                .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
                .collect())
        } else {
            Ok(v.iter().flat_map(|&x| x.to_le_bytes()).collect())
        }
    }
}

impl View for Lazy<'_> {
    fn dtype(&self) -> Dtype {
        if self.half {
            Dtype::F16
        } else {
            Dtype::F32
        }
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn data(&self) -> Cow<'_, [u8]> {
        match self.bytes() {
            Ok(b) => Cow::Owned(b),
            Err(e) => {
                let mut slot = self.error.borrow_mut();
                if slot.is_none() {
                    *slot = Some(e);
                }
                // Right length so the writer stays consistent; the output is discarded afterwards.
                Cow::Owned(vec![0u8; self.data_len()])
            }
        }
    }

    fn data_len(&self) -> usize {
        self.shape.iter().product::<usize>() * if self.half { 2 } else { 4 }
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path.display(), e))
}

fn copy_file(from: &Path, to: &Path) -> Result<()> {
    std::fs::copy(from, to)
        .map(|_| ())
        .map_err(|e| Error::io(from.display(), e))
}

/// Converts one component: checks `want` (plus `optional` keys when present) against the weights,
/// writes `<out>/<name>/<out_file>` and copies `config.json`.
#[allow(clippy::too_many_arguments)]
fn component(
    input: &Path,
    out: &Path,
    name: &str,
    stem: &str,
    out_file: &str,
    want: Vec<(String, Vec<usize>)>,
    optional: &[&str],
    half: bool,
) -> Result<ComponentReport> {
    let dir = input.join(name);
    let (src, path) = Source::open(&dir, stem)?;
    let have = src.layout();
    let mut want = want;
    // Buffers some checkpoints carry (e.g. the text encoder's position_ids) are dropped, not converted.
    let have_checked: Vec<(String, Vec<usize>)> = have
        .iter()
        .filter(|(k, _)| !optional.contains(&k.as_str()))
        .cloned()
        .collect();
    want.sort();
    check_layout_lists(&want, &have_checked)
        .map_err(|e| Error::WeightMismatch(format!("{}: {}", path.display(), e.message())))?;
    let error = RefCell::new(None);
    let views: Vec<(String, Lazy<'_>)> = want
        .iter()
        .map(|(k, s)| {
            (
                k.clone(),
                Lazy {
                    src: &src,
                    name: k.clone(),
                    shape: s.clone(),
                    half,
                    error: &error,
                },
            )
        })
        .collect();
    let parameters = want.iter().map(|(_, s)| s.iter().product::<usize>()).sum();
    let od = out.join(name);
    std::fs::create_dir_all(&od).map_err(|e| Error::io(od.display(), e))?;
    copy_file(&dir.join("config.json"), &od.join("config.json"))?;
    let target = od.join(out_file);
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), "pt".to_string());
    safetensors::serialize_to_file(views, Some(meta), &target)
        .map_err(|e| Error::io(target.display(), e))?;
    if let Some(e) = error.into_inner() {
        return Err(Error::WeightMismatch(format!(
            "{}: {}",
            path.display(),
            e.message()
        )));
    }
    Ok(ComponentReport {
        name: name.to_string(),
        tensors: want.len(),
        parameters,
    })
}

fn unet_layout(dir: &Path) -> Result<Vec<(String, Vec<usize>)>> {
    let cfg = UNetConfig::from_dir(dir)?;
    let hidden = match cfg.kind {
        UNetKind::Multiview => {
            // The regressors' width is hard-coded in the original class; read it from the weights.
            let (src, _) = Source::open(dir, "diffusion_pytorch_model")?;
            src.layout()
                .into_iter()
                .find(|(k, _)| k == "elevation_regressor.linear_in.0.weight")
                .and_then(|(_, s)| s.first().copied())
                .unwrap_or(1280)
        }
        UNetKind::Canonical => 0,
    };
    Ok(cfg.expected_layout(hidden))
}

fn scheduler(input: &Path, out: &Path, name: &str, ddpm: bool) -> Result<()> {
    let from = input.join(name).join("scheduler_config.json");
    let text = read_text(&from)?;
    if ddpm {
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::format(format!("{}: not valid JSON: {e}", from.display())))?;
        if v.get("_class_name").and_then(|c| c.as_str()) != Some("DDPMScheduler") {
            return Err(Error::format(format!(
                "{}: expected a DDPMScheduler config",
                from.display()
            )));
        }
    } else {
        DdimConfig::from_json(&text)
            .map_err(|e| Error::format(format!("{}: {}", from.display(), e.message())))?;
    }
    let od = out.join(name);
    std::fs::create_dir_all(&od).map_err(|e| Error::io(od.display(), e))?;
    copy_file(&from, &od.join("scheduler_config.json"))
}

/// The fixed prompt embeddings: `normal_embeds.pt` / `clr_embeds.pt` in `dir` (each one tensor
/// `[views, tokens, D]`), checked against the UNet's views and cross-attention width.
fn prompt_embeds(dir: &Path, out: &Path, ucfg: &UNetConfig) -> Result<()> {
    let mut tensors = Vec::new();
    for (file, key) in [
        ("normal_embeds.pt", NORMAL_KEY),
        ("clr_embeds.pt", COLOR_KEY),
    ] {
        let path = dir.join(file);
        let p = PthCheckpoint::open(&path)?;
        let [t] = p.tensors() else {
            return Err(Error::format(format!(
                "{}: expected one tensor, found {}",
                path.display(),
                p.tensors().len()
            )));
        };
        let ok = t.shape.len() == 3
            && t.shape[0] == ucfg.num_views
            && t.shape[2] == ucfg.cross_attention_dim;
        if !ok {
            return Err(Error::WeightMismatch(format!(
                "{}: shape {:?}, expected [{}, tokens, {}]",
                path.display(),
                t.shape,
                ucfg.num_views,
                ucfg.cross_attention_dim
            )));
        }
        tensors.push((key, t.shape.clone(), p.read_f32(t)?));
    }
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(k, s, d)| {
            safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), bytemuck::cast_slice(d))
                .map(|v| (k.to_string(), v))
                .map_err(|e| Error::internal(format!("prompt embeddings {k}: {e}")))
        })
        .collect::<Result<_>>()?;
    let bytes = safetensors::serialize(views, None)
        .map_err(|e| Error::internal(format!("prompt embeddings: {e}")))?;
    let target = out.join(PROMPT_FILE);
    std::fs::write(&target, bytes).map_err(|e| Error::io(target.display(), e))
}

fn convert_into(
    stage: PipelineStage,
    input: &Path,
    out: &Path,
    opts: &PipelineConvertOptions,
) -> Result<PipelineReport> {
    let dm = "diffusion_pytorch_model";
    let mut reports = Vec::new();
    let parameters = |l: &[(String, Vec<usize>)]| -> usize {
        l.iter().map(|(_, s)| s.iter().product::<usize>()).sum()
    };
    let vae = |out: &Path, half: bool| -> Result<ComponentReport> {
        let cfg = VaeConfig::from_dir(&input.join("vae"))?;
        component(
            input,
            out,
            "vae",
            dm,
            super::vae::WEIGHTS_FILE,
            cfg.expected_layout(),
            &[],
            half,
        )
    };
    let clip = |out: &Path, half: bool| -> Result<(ComponentReport, ClipConfig)> {
        let cfg = ClipConfig::from_dir(&input.join("image_encoder"))?;
        let r = component(
            input,
            out,
            "image_encoder",
            "model",
            super::clip::WEIGHTS_FILE,
            cfg.expected_layout(),
            &[],
            half,
        )?;
        Ok((r, cfg))
    };
    let half = match stage {
        PipelineStage::Multiview => {
            for c in [
                "unet",
                "vae",
                "image_encoder",
                "image_normalizer",
                "scheduler",
            ] {
                if !input.join(c).is_dir() {
                    return Err(Error::invalid(format!(
                        "multi-view checkpoint {}: missing component {c}",
                        input.display()
                    )));
                }
            }
            let ucfg = UNetConfig::from_dir(&input.join("unet"))?;
            if ucfg.kind != UNetKind::Multiview {
                return Err(Error::invalid(format!(
                    "{}: the UNet is not a multi-view UNet",
                    input.join("unet").display()
                )));
            }
            let want = unet_layout(&input.join("unet"))?;
            let half = opts.precision.half_for(parameters(&want));
            reports.push(component(
                input,
                out,
                "unet",
                dm,
                super::unet::WEIGHTS_FILE,
                want,
                &[],
                half,
            )?);
            reports.push(vae(out, half)?);
            let (r, ccfg) = clip(out, half)?;
            reports.push(r);
            let p = ccfg.projection_dim;
            reports.push(component(
                input,
                out,
                "image_normalizer",
                dm,
                super::vae::WEIGHTS_FILE,
                vec![("mean".into(), vec![1, p]), ("std".into(), vec![1, p])],
                &[],
                // The normaliser's mean/std divide the embedding: keep them in f32.
                false,
            )?);
            scheduler(input, out, "scheduler", false)?;
            scheduler(input, out, "image_noising_scheduler", true)?;
            match &opts.prompt_embeds {
                Some(d) => prompt_embeds(d, out, &ucfg)?,
                None if input.join(PROMPT_FILE).is_file() => {
                    copy_file(&input.join(PROMPT_FILE), &out.join(PROMPT_FILE))?
                }
                None => {
                    return Err(Error::invalid(format!(
                        "{}: no {PROMPT_FILE}; pass --prompt-embeds with the folder holding \
                         normal_embeds.pt and clr_embeds.pt (multiview/fixed_prompt_embeds_6view)",
                        input.display()
                    )))
                }
            }
            half
        }
        PipelineStage::Canonicalize => {
            for c in [
                "unet",
                "ref_unet",
                "vae",
                "image_encoder",
                "text_encoder",
                "tokenizer",
                super::canonicalize::SCHEDULER_DIR,
            ] {
                if !input.join(c).is_dir() {
                    return Err(Error::invalid(format!(
                        "canonicalization checkpoint {}: missing component {c}",
                        input.display()
                    )));
                }
            }
            let mut wants = Vec::new();
            for c in ["unet", "ref_unet"] {
                let ucfg = UNetConfig::from_dir(&input.join(c))?;
                if ucfg.kind != UNetKind::Canonical {
                    return Err(Error::invalid(format!(
                        "{}: not a canonicalization UNet",
                        input.join(c).display()
                    )));
                }
                wants.push((c, unet_layout(&input.join(c))?));
            }
            let half = opts
                .precision
                .half_for(wants.iter().map(|(_, w)| parameters(w)).sum());
            for (c, want) in wants {
                reports.push(component(
                    input,
                    out,
                    c,
                    dm,
                    super::unet::WEIGHTS_FILE,
                    want,
                    &[],
                    half,
                )?);
            }
            reports.push(vae(out, half)?);
            reports.push(clip(out, half)?.0);
            let tcfg = ClipTextConfig::from_dir(&input.join("text_encoder"))?;
            reports.push(component(
                input,
                out,
                "text_encoder",
                "model",
                super::clip::WEIGHTS_FILE,
                tcfg.expected_layout(),
                &["text_model.embeddings.position_ids"],
                half,
            )?);
            let td = out.join("tokenizer");
            std::fs::create_dir_all(&td).map_err(|e| Error::io(td.display(), e))?;
            for e in std::fs::read_dir(input.join("tokenizer"))
                .map_err(|e| Error::io(input.join("tokenizer").display(), e))?
            {
                let e = e.map_err(|e| Error::io(input.join("tokenizer").display(), e))?;
                if e.path().is_file() {
                    copy_file(&e.path(), &td.join(e.file_name()))?;
                }
            }
            // The tokenizer must load as the pipeline will load it.
            super::tokenizer::Tokenizer::load(&td)?;
            scheduler(input, out, super::canonicalize::SCHEDULER_DIR, false)?;
            half
        }
    };
    let manifest = serde_json::json!({
        "stdgen_pipeline": match stage {
            PipelineStage::Multiview => "multiview",
            PipelineStage::Canonicalize => "canonicalize",
        },
        "weights_dtype": if half { "float16" } else { "float32" },
        "components": reports.iter().map(|r| serde_json::json!({
            "name": r.name, "tensors": r.tensors, "parameters": r.parameters
        })).collect::<Vec<_>>(),
    });
    let mpath = out.join("stdgen_pipeline.json");
    std::fs::write(&mpath, manifest.to_string()).map_err(|e| Error::io(mpath.display(), e))?;
    Ok(PipelineReport {
        components: reports,
        half,
    })
}

/// Converts the checkpoint folder `input` of `stage` into a stdgen pipeline folder `output` (which must not
/// exist yet). On any error nothing is left at `output`.
pub fn convert_pipeline(
    stage: PipelineStage,
    input: &Path,
    output: &Path,
    opts: &PipelineConvertOptions,
) -> Result<PipelineReport> {
    if !input.is_dir() {
        return Err(Error::invalid(format!(
            "checkpoint folder {} does not exist or is not a folder",
            input.display()
        )));
    }
    if output.exists() {
        return Err(Error::invalid(format!(
            "output {} exists already; give a new folder",
            output.display()
        )));
    }
    let name = output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = output.with_file_name(format!(".{name}.stdgen-tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io(tmp.display(), e))?;
    match convert_into(stage, input, &tmp, opts) {
        Ok(r) => {
            std::fs::rename(&tmp, output).map_err(|e| {
                let _ = std::fs::remove_dir_all(&tmp);
                Error::io(output.display(), e)
            })?;
            Ok(r)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e)
        }
    }
}
