//! Sinusoidal timestep embedding on the GPU (`shaders/timestep_embedding.wgsl`): the UNet's `time_proj`.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `timestep_embedding.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TimestepEmbeddingParams {
    /// Output values (`batch * dim`).
    pub n: u32,
    /// Embedding width.
    pub dim: u32,
    /// `dim / 2` frequencies.
    pub half: u32,
    /// 1 for `cat(cos, sin)` (flip_sin_to_cos).
    pub flip: u32,
    /// `-ln(max_period)` rounded to f32.
    pub neg_log_max_period: f32,
    /// `half - downscale_freq_shift` rounded to f32.
    pub denom: f32,
    /// Factor on the arguments.
    pub scale: f32,
    /// Padding.
    pub _p0: u32,
}
check_params!(
    timestep_embedding::main,
    TimestepEmbeddingParams {
        n,
        dim,
        half,
        flip,
        neg_log_max_period,
        denom,
        scale,
        _p0
    }
);

/// The arguments of diffusers `get_timestep_embedding` (the UNet's `Timesteps` module).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimestepEmbedding {
    /// Embedding width (`embedding_dim`); odd widths end in a zero column.
    pub dim: usize,
    /// `cat(cos, sin)` instead of `cat(sin, cos)`.
    pub flip_sin_to_cos: bool,
    /// Subtracted from `dim / 2` in the frequency exponent's denominator (diffusers default 1).
    pub downscale_freq_shift: f32,
    /// Factor on the arguments (diffusers default 1).
    pub scale: f32,
    /// The longest period (diffusers default 10000).
    pub max_period: f32,
}

impl TimestepEmbedding {
    /// `Timesteps(dim, flip_sin_to_cos, downscale_freq_shift)` as the UNet builds it (scale 1, max_period
    /// 10000).
    pub fn unet(dim: usize, flip_sin_to_cos: bool, downscale_freq_shift: f32) -> TimestepEmbedding {
        TimestepEmbedding {
            dim,
            flip_sin_to_cos,
            downscale_freq_shift,
            scale: 1.0,
            max_period: 10000.0,
        }
    }

    /// `-ln(max_period)` as torch multiplies it into the float32 `arange`: a Python float rounded to f32.
    pub fn neg_log_max_period(&self) -> f32 {
        -(self.max_period as f64).ln() as f32
    }

    /// `half_dim - downscale_freq_shift` (Python floats) rounded to f32 for the division.
    pub fn denom(&self) -> f32 {
        ((self.dim / 2) as f64 - self.downscale_freq_shift as f64) as f32
    }
}

/// Records the embedding of `timesteps` (`[B]`, float; integer timesteps converted to f32 as `t.float()`)
/// into `out` (`[B, dim]`).
pub fn timestep_embedding<'a>(
    rec: &mut Recorder<'a>,
    timesteps: &'a Tensor,
    e: &TimestepEmbedding,
    out: &'a Tensor,
) -> Result<()> {
    let b = timesteps.numel();
    if out.shape != [b, e.dim] || e.dim == 0 {
        return Err(Error::internal(format!(
            "timestep_embedding: timesteps {:?} and out {:?} are not [B] and [B, {}]",
            timesteps.shape, out.shape, e.dim
        )));
    }
    let half = e.dim / 2;
    let bad = !e.max_period.is_finite()
        || e.max_period <= 0.0
        || !e.scale.is_finite()
        || (half > 0 && (e.denom() == 0.0 || !e.denom().is_finite()));
    if bad {
        return Err(Error::invalid(format!(
            "timestep_embedding: {e:?} divides by zero or is not finite (dim / 2 = {half})"
        )));
    }
    let n = u32::try_from(out.numel()).map_err(|_| {
        Error::OverBudget(format!(
            "timestep_embedding: out {:?} exceeds u32 indexing",
            out.shape
        ))
    })?;
    let params = TimestepEmbeddingParams {
        n,
        dim: e.dim as u32,
        half: half as u32,
        flip: e.flip_sin_to_cos as u32,
        neg_log_max_period: e.neg_log_max_period(),
        denom: e.denom(),
        scale: e.scale,
        _p0: 0,
    };
    rec.dispatch(
        &kernel_def!(timestep_embedding::main),
        &[timesteps.buf.all(), out.buf.all()],
        &params,
        n as u64,
    )
}
