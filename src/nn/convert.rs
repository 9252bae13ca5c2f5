//! `.pth` -> safetensors conversion, checked against the model layout.
//!
//! Tensors are gathered from the checkpoint one at a time while the safetensors file is written, so the
//! converter's memory stays near one tensor plus the mapped input. The output appears atomically: it is
//! written to a temporary file beside the target and renamed only when every tensor was written.

use crate::error::{Error, Result};
use crate::nn::config::{LoraTarget, ModelConfig, LORA_MERGED_KEY, METADATA_KEY};
use crate::nn::pth::{PthCheckpoint, PthTensor};
use crate::nn::weights::{check_layout_lists, merge_lora};
use safetensors::tensor::{Dtype, View};
use std::borrow::Cow;
use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// How to convert.
#[derive(Debug, Clone, Default)]
pub struct ConvertOptions {
    /// Model config; `None` assumes [`ModelConfig::stdgen`] and checks the checkpoint against it.
    pub config: Option<ModelConfig>,
    /// Write float16 instead of float32.
    pub half: bool,
    /// Fold `scale * B @ A` into the LoRA-adapted weights and drop the factors.
    pub merge_lora: bool,
}

/// What a conversion wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertReport {
    /// Number of tensors written.
    pub tensors: usize,
    /// Number of parameters written.
    pub parameters: usize,
    /// Size of the output file in bytes.
    pub bytes: u64,
    /// Whether LoRA was merged.
    pub lora_merged: bool,
    /// Whether the output is float16.
    pub half: bool,
    /// The config stored in the output's metadata.
    pub config: ModelConfig,
}

/// One output tensor, produced on demand while the file is written.
struct Lazy<'a> {
    ckpt: &'a PthCheckpoint,
    tensor: &'a PthTensor,
    /// LoRA factors to fold in, when merging.
    lora: Option<(&'a PthTensor, &'a PthTensor, f64)>,
    half: bool,
    /// First failure; `View::data` cannot return errors, so they are parked here and checked afterwards.
    error: &'a RefCell<Option<Error>>,
}

impl Lazy<'_> {
    fn values(&self) -> Result<Vec<f32>> {
        let w = self.ckpt.read_f32(self.tensor)?;
        match self.lora {
            None => Ok(w),
            Some((a, b, scale)) => {
                let av = self.ckpt.read_f32(a)?;
                let bv = self.ckpt.read_f32(b)?;
                merge_lora(
                    &self.tensor.name,
                    &w,
                    &self.tensor.shape,
                    &av,
                    &a.shape,
                    &bv,
                    &b.shape,
                    scale,
                )
            }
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
        &self.tensor.shape
    }

    fn data(&self) -> Cow<'_, [u8]> {
        match self.values() {
            Ok(v) if self.half => Cow::Owned(
                v.iter()
                    .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
                    .collect(),
            ),
            Ok(v) => Cow::Owned(v.iter().flat_map(|&x| x.to_le_bytes()).collect()),
            Err(e) => {
                let mut slot = self.error.borrow_mut();
                if slot.is_none() {
                    *slot = Some(e);
                }
                // Right length so the writer stays consistent; the file is discarded afterwards.
                Cow::Owned(vec![0u8; self.data_len()])
            }
        }
    }

    fn data_len(&self) -> usize {
        self.tensor.numel() * if self.half { 2 } else { 4 }
    }
}

/// Converts the PyTorch checkpoint `input` into a safetensors file at `output`.
pub fn convert(input: &Path, output: &Path, opts: &ConvertOptions) -> Result<ConvertReport> {
    let ckpt = PthCheckpoint::open(input)?;
    let (config, assumed) = match &opts.config {
        Some(c) => (c.clone(), false),
        None => (ModelConfig::stdgen(), true),
    };
    config.validate()?;
    let want = config.expected_layout();
    let have: Vec<(String, Vec<usize>)> = ckpt
        .tensors()
        .iter()
        .map(|t| (t.name.clone(), t.shape.clone()))
        .collect();
    let mut seen = HashMap::new();
    for t in ckpt.tensors() {
        if seen.insert(t.name.as_str(), ()).is_some() {
            return Err(Error::format(format!(
                "{}: tensor {} appears twice",
                input.display(),
                t.name
            )));
        }
    }
    check_layout_lists(&want, &have).map_err(|e| {
        let hint = if assumed {
            " (checked against the released StdGEN layout; pass a config for other model sizes)"
        } else {
            ""
        };
        Error::WeightMismatch(format!("{}: {}{hint}", input.display(), e.message()))
    })?;

    let by_name: HashMap<&str, &PthTensor> = ckpt
        .tensors()
        .iter()
        .map(|t| (t.name.as_str(), t))
        .collect();
    let targets: HashMap<String, LoraTarget> = config
        .lora_targets()
        .into_iter()
        .map(|t| (t.base.clone(), t))
        .collect();
    let error = RefCell::new(None);
    let mut views = Vec::with_capacity(want.len());
    let mut parameters = 0usize;
    for (name, _) in &want {
        if opts.merge_lora && name.contains("_lora_") {
            continue;
        }
        let tensor = by_name.get(name.as_str()).copied().ok_or_else(|| {
            Error::internal(format!("{name} passed the layout check but is absent"))
        })?;
        let lora = match (opts.merge_lora, targets.get(name)) {
            (true, Some(t)) => {
                let a = by_name.get(t.a.as_str()).copied();
                let b = by_name.get(t.b.as_str()).copied();
                match (a, b) {
                    (Some(a), Some(b)) => Some((a, b, config.lora_scale)),
                    _ => {
                        return Err(Error::internal(format!(
                            "LoRA factors of {name} passed the check but are absent"
                        )))
                    }
                }
            }
            _ => None,
        };
        parameters += tensor.numel();
        views.push((
            name.clone(),
            Lazy {
                ckpt: &ckpt,
                tensor,
                lora,
                half: opts.half,
                error: &error,
            },
        ));
    }
    let count = views.len();

    let mut meta = HashMap::new();
    meta.insert(METADATA_KEY.to_string(), config.to_json_string());
    meta.insert(LORA_MERGED_KEY.to_string(), opts.merge_lora.to_string());
    meta.insert("format".to_string(), "pt".to_string());

    let tmp = temp_path(output);
    let written = safetensors::serialize_to_file(views, Some(meta), &tmp)
        .map_err(|e| Error::io(tmp.display(), e));
    let failure = match written {
        Err(e) => Some(e),
        Ok(()) => error.into_inner(),
    };
    if let Some(e) = failure {
        // Best effort: the temporary may not exist if writing failed early.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    if let Err(e) = std::fs::rename(&tmp, output) {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(output.display(), e));
    }
    let bytes = std::fs::metadata(output)
        .map_err(|e| Error::io(output.display(), e))?
        .len();
    Ok(ConvertReport {
        tensors: count,
        parameters,
        bytes,
        lora_merged: opts.merge_lora,
        half: opts.half,
        config,
    })
}

/// A sibling of `output` (same directory, so the final rename is atomic) that no one else uses.
fn temp_path(output: &Path) -> PathBuf {
    let name = output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    output.with_file_name(format!(".{name}.stdgen-tmp-{}", std::process::id()))
}
