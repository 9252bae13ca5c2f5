//! CPU reference of `shaders/timestep_embedding.wgsl`: diffusers `get_timestep_embedding`.
//!
//! The arguments are formed in f32 in torch's order (so they are the ones the original feeds to sin/cos);
//! `exp`, `sin` and `cos` are evaluated in f64 and rounded once, so the reference is the correctly rounded
//! result of torch's float32 formula.

use crate::kernels::timestep_embedding::TimestepEmbedding;

/// `[timesteps.len(), e.dim]`: per row `cat(sin a, cos a)` (or `cat(cos a, sin a)` with flip_sin_to_cos),
/// `a_i = scale * (t * exp(-ln(max_period) * i / (dim/2 - shift)))`, and a zero column for an odd `dim`.
pub fn timestep_embedding(timesteps: &[f32], e: &TimestepEmbedding) -> Vec<f32> {
    let dim = e.dim;
    let half = dim / 2;
    let mut out = vec![0.0f32; timesteps.len() * dim];
    // One iteration per invocation of the kernel.
    for (i, o) in out.iter_mut().enumerate() {
        let (b, j) = (i / dim, i % dim);
        if j >= 2 * half {
            *o = 0.0;
            continue;
        }
        let k = if e.flip_sin_to_cos {
            (j + half) % (2 * half)
        } else {
            j
        };
        let idx = k % half;
        let exponent = e.neg_log_max_period() * idx as f32 / e.denom();
        let f = (exponent as f64).exp() as f32;
        let a = (e.scale * (timesteps[b] * f)) as f64;
        *o = if k < half { a.sin() } else { a.cos() } as f32;
    }
    out
}
