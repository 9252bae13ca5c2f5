//! CPU reference of `shaders/layernorm.wgsl`: LayerNorm over the last dimension (biased variance, as
//! PyTorch), optionally followed by the adaLN modulation `y * (1 + scale) + shift` of the ViT encoder.
//!
//! Mean and variance are accumulated in f64 (two passes, like the kernel's two reductions), so the reference
//! is at least as accurate as the GPU's f32 workgroup reduction it is compared with.

/// adaLN modulation of a LayerNorm: rows are split into groups of `rows_per_group` consecutive rows (one
/// group per view), and group `g` uses `shift[g*stride..][..dim]` and `scale[g*stride..][..dim]`.
///
/// `stride` lets `shift`/`scale` be slices of the `[groups, 4*dim]` adaLN output (`&ada[k*dim..]`, stride
/// `4*dim`) without copying.
#[derive(Debug, Clone, Copy)]
pub struct Modulation<'a> {
    /// Shift values; group `g` starts at `g * stride`.
    pub shift: &'a [f32],
    /// Scale values (applied as `1 + scale`); group `g` starts at `g * stride`.
    pub scale: &'a [f32],
    /// Rows per group (tokens per view).
    pub rows_per_group: usize,
    /// Distance in elements between the vectors of consecutive groups.
    pub stride: usize,
}

/// LayerNorm of `rows` rows of `dim` values: `(x - mean) / sqrt(var + eps) * gamma + beta`, then the
/// optional modulation. Panics if a slice is too short for the given sizes (a caller bug).
pub fn layernorm(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    rows: usize,
    dim: usize,
    eps: f32,
    modulation: Option<Modulation<'_>>,
) -> Vec<f32> {
    let mut out = vec![0.0f32; rows * dim];
    for r in 0..rows {
        let row = &x[r * dim..(r + 1) * dim];
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / dim as f64;
        let var = row
            .iter()
            .map(|&v| (v as f64 - mean) * (v as f64 - mean))
            .sum::<f64>()
            / dim as f64;
        let rstd = 1.0 / (var + eps as f64).sqrt();
        let g = modulation.map(|m| r / m.rows_per_group.max(1));
        for j in 0..dim {
            let mut y = ((row[j] as f64 - mean) * rstd) as f32 * gamma[j] + beta[j];
            if let (Some(m), Some(g)) = (modulation, g) {
                y = y * (1.0 + m.scale[g * m.stride + j]) + m.shift[g * m.stride + j];
            }
            out[r * dim + j] = y;
        }
    }
    out
}
