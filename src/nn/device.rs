//! What the GPU stages of the network share: Linear and LayerNorm layers on the device, and the context a
//! forward pass threads through its stages (trace, progress, per-stage GPU time).

use crate::error::{Error, Result};
use crate::gpu::{Budget, DType, Gpu, Recorder, Tensor, Timings};
use crate::kernels::layernorm::{layernorm, Modulation};
use crate::kernels::matmul::record_matmul;
use crate::kernels::Act;
use crate::nn::load::{Linear, Norm};
use crate::nn::trace::Trace;
use crate::nn::weights::TensorFile;
use std::sync::Arc;

/// Uploads `data` as a tensor of `shape`.
pub(crate) fn upload(
    gpu: &Gpu,
    b: &Arc<Budget>,
    name: &str,
    shape: &[usize],
    data: &[f32],
) -> Result<Tensor> {
    Tensor::from_slice(gpu, b, name, shape, data)
}

/// How a model's matmul and conv weights are stored on the device. Biases, norms and embeddings stay f32
/// either way; every sum is f32 (the kernels widen f16 weights on load).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WeightPrecision {
    /// As the component's weights file stores them (the default): float16 where its conv and Linear
    /// weights are all float16 (a folder converted with `--half`, or by default at full size), float32
    /// otherwise (float32 or bfloat16 files; bfloat16's range does not fit float16).
    #[default]
    Stored,
    /// float32 weights, whatever the file stores (f16 files are widened exactly).
    F32,
    /// float16 weights (nearest-even rounding), half the device memory; a weight beyond the f16 range is
    /// refused with an error naming it.
    F16,
}

impl WeightPrecision {
    /// The device storage this choice gives for the weights file `file`: [`WeightPrecision::Stored`]
    /// looks at the dtypes of its tensors of rank 2 or more (the conv and Linear weights).
    pub fn resolve(self, file: &TensorFile) -> DType {
        match self {
            WeightPrecision::F32 => DType::F32,
            WeightPrecision::F16 => DType::F16,
            WeightPrecision::Stored => {
                let mut weights = file.dtypes().filter(|(_, rank)| *rank >= 2).peekable();
                if weights.peek().is_some() && weights.all(|(d, _)| d == safetensors::Dtype::F16) {
                    DType::F16
                } else {
                    DType::F32
                }
            }
        }
    }
}

/// Uploads a matmul/conv weight of `shape` stored as `dtype` on the device.
pub(crate) fn upload_weight(
    dtype: DType,
    gpu: &Gpu,
    b: &Arc<Budget>,
    name: &str,
    shape: &[usize],
    data: &[f32],
) -> Result<Tensor> {
    match dtype {
        DType::F32 => Tensor::from_slice(gpu, b, name, shape, data),
        DType::F16 => Tensor::from_slice_f16(gpu, b, name, shape, data),
    }
}

/// A Linear layer on the device: `w [out, in]` (f32 or f16), optional `b [out]` (f32).
pub(crate) struct DevLinear {
    pub(crate) w: Tensor,
    pub(crate) b: Option<Tensor>,
    pub(crate) inp: usize,
    pub(crate) out: usize,
}

impl DevLinear {
    pub(crate) fn upload(gpu: &Gpu, budget: &Arc<Budget>, name: &str, l: &Linear) -> Result<Self> {
        DevLinear::upload_with(gpu, budget, name, l, DType::F32)
    }

    /// [`DevLinear::upload`] with the weight matrix stored as `dtype` (the bias stays f32).
    pub(crate) fn upload_with(
        gpu: &Gpu,
        budget: &Arc<Budget>,
        name: &str,
        l: &Linear,
        dtype: DType,
    ) -> Result<Self> {
        Ok(DevLinear {
            w: upload_weight(dtype, gpu, budget, name, &[l.out, l.inp], &l.w)?,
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

    /// Records `out = act(x · wᵀ + b)`.
    pub(crate) fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        x: &'a Tensor,
        act: Act,
        out: &'a Tensor,
    ) -> Result<()> {
        record_matmul(rec, x, &self.w, self.b.as_ref(), None, act, out)
    }
}

/// A LayerNorm on the device.
pub(crate) struct DevNorm {
    gamma: Tensor,
    beta: Tensor,
    eps: f32,
}

impl DevNorm {
    pub(crate) fn upload(gpu: &Gpu, budget: &Arc<Budget>, name: &str, n: &Norm) -> Result<Self> {
        let d = n.gamma.len();
        Ok(DevNorm {
            gamma: Tensor::from_slice(gpu, budget, &format!("{name} gamma"), &[d], &n.gamma)?,
            beta: Tensor::from_slice(gpu, budget, &format!("{name} beta"), &[d], &n.beta)?,
            eps: n.eps,
        })
    }

    /// Records `out = LN(x)` (with the camera modulation `LN(x) * (1 + scale) + shift` when given).
    pub(crate) fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        x: &'a Tensor,
        m: Option<Modulation<'a>>,
        out: &'a Tensor,
    ) -> Result<()> {
        layernorm(rec, x, &self.gamma, &self.beta, self.eps, m, out)
    }
}

/// GPU time of a forward pass per stage ("encoder", "transformer"), with per-kernel detail.
#[derive(Debug, Clone, Default)]
pub struct ForwardStats {
    /// (stage, timings) in first-seen order.
    pub stages: Vec<(&'static str, Timings)>,
}

impl ForwardStats {
    fn add(&mut self, stage: &'static str, t: &Timings) {
        match self.stages.iter_mut().find(|s| s.0 == stage) {
            Some(s) => s.1.merge(t),
            None => self.stages.push((stage, t.clone())),
        }
    }
}

/// What a forward pass threads through its stages: the optional trace, the progress callback (between
/// submissions; returning false cancels) and the per-stage GPU time.
pub(crate) struct Run<'r> {
    pub(crate) trace: Option<&'r mut Trace>,
    pub(crate) progress: &'r mut dyn FnMut(f32) -> bool,
    pub(crate) stats: &'r mut ForwardStats,
    /// Submissions done and expected, for the progress fraction.
    pub(crate) done: f32,
    pub(crate) steps: f32,
}

impl Run<'_> {
    /// Runs `rec` and adds its GPU time to `stage`.
    pub(crate) fn submit(&mut self, stage: &'static str, rec: Recorder<'_>) -> Result<()> {
        let t = rec.submit()?;
        self.stats.add(stage, &t);
        Ok(())
    }

    /// Downloads `x` into the trace as `name` with `shape`, when tracing.
    pub(crate) fn trace(&mut self, name: &str, shape: &[usize], x: &Tensor) -> Result<()> {
        if let Some(tr) = self.trace.as_deref_mut() {
            tr.record(name, shape, &x.to_vec()?);
        }
        Ok(())
    }

    /// One submission done: reports progress, or [`Error::Cancelled`] if the callback says stop.
    pub(crate) fn step(&mut self) -> Result<()> {
        self.done += 1.0;
        if (self.progress)(self.done / self.steps) {
            Ok(())
        } else {
            Err(Error::Cancelled)
        }
    }
}
