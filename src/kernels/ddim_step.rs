//! One DDIM sampler step on the GPU (`shaders/ddim_step.wgsl`): latents and model output in, the latents of
//! the previous timestep out. The per-step scalars come from the scheduler (`nn::diffusion::ddim`), which
//! computes them once per step on the host.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// What the model predicts (diffusers' `prediction_type`); the value is the WGSL `prediction` parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Prediction {
    /// The noise (`epsilon`).
    Epsilon = 0,
    /// The clean sample (`sample`).
    Sample = 1,
    /// The velocity `sqrt(a) eps - sqrt(1-a) x0` (`v_prediction`).
    V = 2,
}

/// The scalars of one step, as the scheduler computes them (f32, in torch's order of operations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCoefficients {
    /// What the model output means.
    pub prediction: Prediction,
    /// `sqrt(alpha_prod_t)`.
    pub sqrt_alpha_prod_t: f32,
    /// `sqrt(1 - alpha_prod_t)`.
    pub sqrt_beta_prod_t: f32,
    /// `sqrt(alpha_prod_t_prev)`.
    pub sqrt_alpha_prod_t_prev: f32,
    /// `sqrt(1 - alpha_prod_t_prev - std_dev_t^2)`, the factor of the predicted noise.
    pub direction: f32,
    /// `eta * sqrt(variance)`, the factor of the variance noise; the noise is added only when `eta > 0`.
    pub std_dev_t: f32,
    /// Whether variance noise is added (diffusers: `eta > 0`).
    pub add_noise: bool,
    /// `clip_sample_range` when the predicted clean sample is clipped (`clip_sample`).
    pub clip_range: Option<f32>,
}

impl StepCoefficients {
    /// The push constants for `n` values.
    pub fn params(&self, n: u32) -> DdimStepParams {
        DdimStepParams {
            n,
            prediction: self.prediction as u32,
            add_noise: self.add_noise as u32,
            clip: self.clip_range.is_some() as u32,
            sqrt_alpha_prod_t: self.sqrt_alpha_prod_t,
            sqrt_beta_prod_t: self.sqrt_beta_prod_t,
            sqrt_alpha_prod_t_prev: self.sqrt_alpha_prod_t_prev,
            direction: self.direction,
            std_dev_t: self.std_dev_t,
            clip_range: self.clip_range.unwrap_or(0.0),
            _p0: 0,
            _p1: 0,
        }
    }
}

/// Push constants of `ddim_step.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct DdimStepParams {
    /// Number of values.
    pub n: u32,
    /// [`Prediction`] as its `u32` value.
    pub prediction: u32,
    /// 1: add `std_dev_t * noise`.
    pub add_noise: u32,
    /// 1: clamp the predicted clean sample to `[-clip_range, clip_range]`.
    pub clip: u32,
    /// See [`StepCoefficients`].
    pub sqrt_alpha_prod_t: f32,
    /// See [`StepCoefficients`].
    pub sqrt_beta_prod_t: f32,
    /// See [`StepCoefficients`].
    pub sqrt_alpha_prod_t_prev: f32,
    /// See [`StepCoefficients`].
    pub direction: f32,
    /// See [`StepCoefficients`].
    pub std_dev_t: f32,
    /// See [`StepCoefficients`].
    pub clip_range: f32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(
    ddim_step::main,
    DdimStepParams {
        n,
        prediction,
        add_noise,
        clip,
        sqrt_alpha_prod_t,
        sqrt_beta_prod_t,
        sqrt_alpha_prod_t_prev,
        direction,
        std_dev_t,
        clip_range,
        _p0,
        _p1
    }
);

/// Records one step: `out = step(sample, model_output, noise)`. All tensors need the same element count;
/// `noise` is required when `c.add_noise` and ignored otherwise. `out` may be `sample` (in place).
pub fn record_ddim_step<'a>(
    rec: &mut Recorder<'a>,
    c: &StepCoefficients,
    sample: &'a Tensor,
    model_output: &'a Tensor,
    noise: Option<&'a Tensor>,
    out: &'a Tensor,
) -> Result<()> {
    let n = sample.numel();
    if model_output.numel() != n || out.numel() != n || noise.is_some_and(|z| z.numel() != n) {
        return Err(Error::invalid(format!(
            "ddim_step: element counts differ: sample {:?}, model output {:?}, noise {:?}, out {:?}",
            sample.shape,
            model_output.shape,
            noise.map(|z| &z.shape),
            out.shape
        )));
    }
    if c.add_noise && noise.is_none() {
        return Err(Error::invalid(
            "ddim_step: eta > 0 needs variance noise (none given)",
        ));
    }
    let n32 = u32::try_from(n)
        .map_err(|_| Error::OverBudget(format!("ddim_step: {n} values exceed u32 indexing")))?;
    let params = c.params(n32);
    // Without noise the binding is never read; the model output stands in (two read-only bindings of one
    // buffer are allowed).
    let z = if c.add_noise {
        noise.unwrap_or(model_output)
    } else {
        model_output
    };
    rec.dispatch(
        &kernel_def!(ddim_step::main),
        &[
            sample.buf.all(),
            model_output.buf.all(),
            z.buf.all(),
            out.buf.all(),
        ],
        &params,
        n as u64,
    )
}
