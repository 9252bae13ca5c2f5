//! What both diffusion pipelines share: where their random draws come from, the per-step progress and
//! cancel contract, the sampler options and the checks on them, and the small host-side tensor steps
//! (classifier-free guidance, batch repetition) they do as the original does them in f32.

use super::noise::GaussianNoise;
use crate::error::{Error, Result};

/// The most denoising steps a caller may ask for (diffusers allows up to `num_train_timesteps`; the
/// scheduler refuses more than that too).
pub const MAX_STEPS: usize = 1000;

/// Where a pipeline's random draws come from.
pub enum Draws<'a> {
    /// A seeded Gaussian source, drawn in the original pipeline's order.
    Seeded(GaussianNoise),
    /// Named tensors (a golden case), looked up under the name the trace records each draw as.
    Named(&'a dyn Fn(&str) -> Option<Vec<f32>>),
}

impl Draws<'_> {
    /// The draw `name` of `n` values.
    pub(crate) fn draw(&mut self, name: &str, n: usize) -> Result<Vec<f32>> {
        match self {
            Draws::Seeded(g) => Ok(g.draw(n)),
            Draws::Named(f) => {
                let v = f(name).ok_or_else(|| {
                    Error::invalid(format!("noise input: no tensor {name} in the case"))
                })?;
                if v.len() != n {
                    return Err(Error::invalid(format!(
                        "noise input {name}: {} values, expected {n}",
                        v.len()
                    )));
                }
                Ok(v)
            }
        }
    }
}

/// The sampler options both pipelines take.
#[derive(Debug, Clone, PartialEq)]
pub struct SamplerOptions {
    /// Denoising steps per sampling loop.
    pub steps: usize,
    /// Classifier-free guidance scale (1 turns guidance off in the original only by skipping the
    /// unconditional rows; stdgen always runs both rows, as the released settings do).
    pub guidance: f32,
    /// DDIM eta (0 deterministic, 1 ancestral).
    pub eta: f32,
}

impl SamplerOptions {
    /// Refuses absurd values, naming them.
    pub fn check(&self) -> Result<()> {
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(Error::invalid(format!(
                "steps is {}; expected 1..={MAX_STEPS}",
                self.steps
            )));
        }
        if !self.guidance.is_finite() || !(0.0..=100.0).contains(&self.guidance) {
            return Err(Error::invalid(format!(
                "guidance is {}; expected a finite value in 0..=100",
                self.guidance
            )));
        }
        if !self.eta.is_finite() || !(0.0..=1.0).contains(&self.eta) {
            return Err(Error::invalid(format!(
                "eta is {}; expected 0..=1",
                self.eta
            )));
        }
        Ok(())
    }
}

/// Reports a finished step; a `false` from the callback cancels with [`Error::Cancelled`].
pub(crate) fn report(
    progress: &mut dyn FnMut(usize, usize) -> bool,
    done: usize,
    total: usize,
) -> Result<()> {
    if progress(done, total) {
        Ok(())
    } else {
        Err(Error::Cancelled)
    }
}

/// `u + g (c - u)` elementwise, in f32 as torch computes it.
pub(crate) fn guide(u: &[f32], c: &[f32], g: f32) -> Vec<f32> {
    u.iter().zip(c).map(|(&u, &c)| u + g * (c - u)).collect()
}

/// `x` repeated `times` times along the batch.
pub(crate) fn repeat(x: &[f32], times: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len() * times);
    for _ in 0..times {
        out.extend_from_slice(x);
    }
    out
}

/// `clamp(x / 2 + 0.5, 0, 1)`: the pipelines' decoded image in [0, 1].
pub(crate) fn to_unit(x: &[f32]) -> Vec<f32> {
    x.iter().map(|v| (v / 2.0 + 0.5).clamp(0.0, 1.0)).collect()
}
