//! Memory-mapped safetensors weights with their model config.
//!
//! The file stays mapped; tensors are converted to f32 only when asked for, so loading holds about one copy
//! of the weights (the page cache) instead of two.

use crate::error::{Error, Result};
use crate::io::MappedFile;
use crate::nn::config::{ModelConfig, LORA_MERGED_KEY, METADATA_KEY};
use safetensors::tensor::{Dtype, Metadata, TensorInfo};
use safetensors::SafeTensors;
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// A safetensors weights file, mapped, with the model config it belongs to.
pub struct Weights {
    map: MappedFile,
    /// Start of the data section in the file (8-byte length + header).
    data_start: usize,
    metadata: Metadata,
    config: ModelConfig,
    lora_merged: bool,
}

impl Weights {
    /// Opens a file written by the converter: the config comes from its `__metadata__`.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_inner(path, None)
    }

    /// Opens a plain safetensors file (no stdgen metadata, e.g. exported from PyTorch) with an explicit config.
    /// A config in the file's metadata, if any, must equal `config`.
    pub fn open_with_config(path: &Path, config: ModelConfig) -> Result<Self> {
        Self::open_inner(path, Some(config))
    }

    fn open_inner(path: &Path, supplied: Option<ModelConfig>) -> Result<Self> {
        let shown = path.display();
        let map = MappedFile::open(path)?;
        // Validates the header (offsets inside the file, no overlaps) once, up front.
        let (n, metadata) = SafeTensors::read_metadata(&map)
            .map_err(|e| Error::format(format!("{shown}: not a valid safetensors file: {e}")))?;
        SafeTensors::deserialize(&map)
            .map_err(|e| Error::format(format!("{shown}: not a valid safetensors file: {e}")))?;
        let meta = metadata.metadata().clone().unwrap_or_default();
        let stored = meta
            .get(METADATA_KEY)
            .map(|s| ModelConfig::from_json_str(s))
            .transpose()
            .map_err(|e| {
                Error::format(format!(
                    "{shown}: __metadata__.{METADATA_KEY}: {}",
                    e.message()
                ))
            })?;
        let config = match (stored, supplied) {
            (Some(s), Some(c)) if s != c => {
                return Err(Error::WeightMismatch(format!(
                    "{shown}: the supplied config differs from the one in __metadata__.{METADATA_KEY}"
                )))
            }
            (Some(s), _) => s,
            (None, Some(c)) => c,
            (None, None) => {
                return Err(Error::format(format!(
                    "{shown}: no __metadata__.{METADATA_KEY} (convert the checkpoint with stdgen, or supply a config)"
                )))
            }
        };
        let lora_merged = meta.get(LORA_MERGED_KEY).is_some_and(|v| v == "true");
        Ok(Weights {
            map,
            data_start: 8 + n,
            metadata,
            config,
            lora_merged,
        })
    }

    /// Drops this process's resident pages of the mapping; they are read from the file again on the next
    /// access. A loader that has uploaded what it read calls this so host memory stays near one copy of the
    /// weights rather than the copy plus the touched file pages. Best effort: errors are ignored.
    pub fn release_pages(&self) {
        self.map.release_pages();
    }

    /// The model config.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Whether the LoRA updates are already folded into the base weights (then no `*_lora_*` tensors exist).
    pub fn lora_merged(&self) -> bool {
        self.lora_merged
    }

    /// Names and shapes of every tensor in the file, sorted by name.
    pub fn layout(&self) -> BTreeMap<String, Vec<usize>> {
        self.metadata
            .tensors()
            .into_iter()
            .map(|(k, v)| (k, v.shape.clone()))
            .collect()
    }

    /// Checks the tensors against `config.expected_layout()` (without LoRA factors when merged); every
    /// missing, unexpected or mis-shaped tensor is named with its shape in one error.
    pub fn check_layout(&self, config: &ModelConfig) -> Result<()> {
        let merged = self.lora_merged;
        self.check_expected(config, |k| !(merged && k.contains("_lora_")))
    }

    /// Checks a separately supplied LoRA adapter (e.g. the StdGEN++ face branch) against the `*_lora_*`
    /// entries of `config.expected_layout()`: it must hold exactly those tensors, at those shapes.
    pub fn check_adapter_layout(&self, config: &ModelConfig) -> Result<()> {
        self.check_expected(config, |k| k.contains("_lora_"))
    }

    /// The file's tensors against the entries of `config.expected_layout()` that `keep` selects.
    fn check_expected(&self, config: &ModelConfig, keep: impl Fn(&str) -> bool) -> Result<()> {
        let mut want = config.expected_layout();
        want.retain(|(k, _)| keep(k));
        let have: Vec<(String, Vec<usize>)> = self.layout().into_iter().collect();
        check_layout_lists(&want, &have)
    }

    fn info(&self, name: &str) -> Result<&TensorInfo> {
        self.metadata
            .info(name)
            .ok_or_else(|| Error::WeightMismatch(format!("tensor {name} is not in the weights")))
    }

    /// Shape of tensor `name`.
    pub fn shape(&self, name: &str) -> Result<&[usize]> {
        Ok(&self.info(name)?.shape)
    }

    /// Tensor `name` as f32: borrowed from the map when stored as aligned f32, converted from f16/bf16.
    pub fn f32(&self, name: &str) -> Result<Cow<'_, [f32]>> {
        tensor_f32(&self.map, self.data_start, name, self.info(name)?)
    }

    /// `W + scale * B @ A` for a LoRA-adapted base weight, or `W` itself for any other tensor and for files
    /// whose LoRA is already merged.
    pub fn merged(&self, base_key: &str) -> Result<Vec<f32>> {
        let w = self.f32(base_key)?;
        if self.lora_merged {
            return Ok(w.into_owned());
        }
        let Some(t) = self
            .config
            .lora_targets()
            .into_iter()
            .find(|t| t.base == base_key)
        else {
            return Ok(w.into_owned());
        };
        let a = self.f32(&t.a)?;
        let b = self.f32(&t.b)?;
        merge_lora(
            base_key,
            &w,
            self.shape(base_key)?,
            &a,
            self.shape(&t.a)?,
            &b,
            self.shape(&t.b)?,
            self.config.lora_scale,
        )
    }
}

/// `W + scale * B @ A` with `W [out, in]`, `A [r, in]`, `B [out, r]`, accumulated in f64.
#[allow(clippy::too_many_arguments)]
pub fn merge_lora(
    name: &str,
    w: &[f32],
    w_shape: &[usize],
    a: &[f32],
    a_shape: &[usize],
    b: &[f32],
    b_shape: &[usize],
    scale: f64,
) -> Result<Vec<f32>> {
    let (&[out, inp], &[r, a_in], &[b_out, b_r]) = (w_shape, a_shape, b_shape) else {
        return Err(Error::WeightMismatch(format!(
            "LoRA on {name}: W {w_shape:?}, A {a_shape:?}, B {b_shape:?} are not all 2-D"
        )));
    };
    if a_in != inp
        || b_out != out
        || b_r != r
        || w.len() != out * inp
        || a.len() != r * inp
        || b.len() != out * r
    {
        return Err(Error::WeightMismatch(format!(
            "LoRA on {name}: W {w_shape:?}, A {a_shape:?}, B {b_shape:?} do not compose as W + B @ A"
        )));
    }
    // Row by row, k outer and the row inner, so A is read contiguously (a column walk of A made the
    // released model's merge take a minute); each element still sums its r products in k order.
    let mut m = Vec::with_capacity(out * inp);
    let mut acc = vec![0.0f64; inp];
    for (wrow, brow) in w.chunks_exact(inp).zip(b.chunks_exact(r)) {
        acc.fill(0.0);
        for (&bv, arow) in brow.iter().zip(a.chunks_exact(inp)) {
            let bv = f64::from(bv);
            for (s, &av) in acc.iter_mut().zip(arow) {
                *s += bv * f64::from(av);
            }
        }
        m.extend(
            wrow.iter()
                .zip(&acc)
                .map(|(&wv, &s)| (f64::from(wv) + scale * s) as f32),
        );
    }
    Ok(m)
}

/// Compares a wanted layout against the one found, naming every difference with its shape.
pub fn check_layout_lists(
    want: &[(String, Vec<usize>)],
    have: &[(String, Vec<usize>)],
) -> Result<()> {
    let have_map: HashMap<&str, &Vec<usize>> = have.iter().map(|(k, s)| (k.as_str(), s)).collect();
    let want_map: HashMap<&str, &Vec<usize>> = want.iter().map(|(k, s)| (k.as_str(), s)).collect();
    let mut problems = Vec::new();
    for (k, s) in want {
        match have_map.get(k.as_str()) {
            None => problems.push(format!("missing {k} {s:?}")),
            Some(h) if *h != s => {
                problems.push(format!("mis-shaped {k}: found {h:?}, expected {s:?}"))
            }
            _ => {}
        }
    }
    for (k, s) in have {
        if !want_map.contains_key(k.as_str()) {
            problems.push(format!("unexpected {k} {s:?}"));
        }
    }
    if problems.is_empty() {
        return Ok(());
    }
    // Name every problem when there are few; a wholly different model would give hundreds of lines, so then
    // the first ones and the counts per kind say enough.
    const SHOWN: usize = 64;
    let count = |p: &str| problems.iter().filter(|x| x.starts_with(p)).count();
    let mut msg = format!(
        "{} tensor(s) do not match the model layout ({} missing, {} unexpected, {} mis-shaped): {}",
        problems.len(),
        count("missing"),
        count("unexpected"),
        count("mis-shaped"),
        problems[..problems.len().min(SHOWN)].join("; ")
    );
    if problems.len() > SHOWN {
        msg.push_str(&format!("; ... and {} more", problems.len() - SHOWN));
    }
    Err(Error::WeightMismatch(msg))
}

/// Tensor `name` described by `info` in the mapped file `map` whose data section starts at `data_start`,
/// as f32: borrowed when stored as aligned f32, converted from f16/bf16.
fn tensor_f32<'m>(
    map: &'m MappedFile,
    data_start: usize,
    name: &str,
    info: &TensorInfo,
) -> Result<Cow<'m, [f32]>> {
    let (a, b) = info.data_offsets;
    let bytes = map
        .get(data_start + a..data_start + b)
        .ok_or_else(|| Error::format(format!("tensor {name}: data outside the file")))?;
    match info.dtype {
        Dtype::F32 => match bytemuck::try_cast_slice::<u8, f32>(bytes) {
            Ok(s) => Ok(Cow::Borrowed(s)),
            // Unaligned (a header length that is not a multiple of 4): copy.
            Err(_) => Ok(Cow::Owned(
                bytes
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            )),
        },
        Dtype::F16 => Ok(Cow::Owned(
            bytes
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
        )),
        Dtype::BF16 => Ok(Cow::Owned(
            bytes
                .chunks_exact(2)
                .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
        )),
        other => Err(Error::format(format!(
            "tensor {name}: unsupported dtype {other:?}"
        ))),
    }
}

/// A plain safetensors file (e.g. a diffusers component's `diffusion_pytorch_model.safetensors`), mapped,
/// without a stdgen model config: the diffusion components take their configs from their own
/// `config.json`.
pub struct TensorFile {
    map: MappedFile,
    data_start: usize,
    metadata: Metadata,
    path: String,
}

impl TensorFile {
    /// Maps `path` and validates its header.
    pub fn open(path: &Path) -> Result<TensorFile> {
        let shown = path.display().to_string();
        let map = MappedFile::open(path)?;
        let (n, metadata) = SafeTensors::read_metadata(&map)
            .map_err(|e| Error::format(format!("{shown}: not a valid safetensors file: {e}")))?;
        SafeTensors::deserialize(&map)
            .map_err(|e| Error::format(format!("{shown}: not a valid safetensors file: {e}")))?;
        Ok(TensorFile {
            map,
            data_start: 8 + n,
            metadata,
            path: shown,
        })
    }

    /// The file's path, for messages.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Names and shapes of every tensor in the file, sorted by name.
    pub fn layout(&self) -> BTreeMap<String, Vec<usize>> {
        self.metadata
            .tensors()
            .into_iter()
            .map(|(k, v)| (k, v.shape.clone()))
            .collect()
    }

    /// The stored dtype and rank of every tensor in the file.
    pub fn dtypes(&self) -> impl Iterator<Item = (Dtype, usize)> + '_ {
        self.metadata
            .tensors()
            .into_values()
            .map(|v| (v.dtype, v.shape.len()))
    }

    /// The shape of tensor `name`; a missing tensor is a named error.
    pub fn shape(&self, name: &str) -> Result<&[usize]> {
        let info = self.metadata.info(name).ok_or_else(|| {
            Error::WeightMismatch(format!("{}: tensor {name} is not in the file", self.path))
        })?;
        Ok(&info.shape)
    }

    /// Tensor `name` as f32 (converted from f16/bf16); a missing tensor is a named error.
    pub fn f32(&self, name: &str) -> Result<Cow<'_, [f32]>> {
        let info = self.metadata.info(name).ok_or_else(|| {
            Error::WeightMismatch(format!("{}: tensor {name} is not in the file", self.path))
        })?;
        tensor_f32(&self.map, self.data_start, name, info)
    }
}
