//! CPU reference of `shaders/group_norm.wgsl`: GroupNorm over `[N, C, HW]` (biased variance, as
//! `torch.nn.GroupNorm`), optionally followed by SiLU.
//!
//! Mean and variance are accumulated in f64 (two passes, like the kernel's two reductions), so the reference
//! is at least as accurate as the GPU's f32 workgroup reduction it is compared with.

use super::activation::silu;

/// GroupNorm of `n` images of `channels` channels of `hw` values in `groups` groups:
/// `(x - mean) / sqrt(var + eps) * gamma[c] + beta[c]` per (image, group), then SiLU if `fuse_silu`.
/// Panics if a slice is too short or `groups` does not divide `channels` (a caller bug).
#[allow(clippy::too_many_arguments)]
pub fn group_norm(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    n: usize,
    channels: usize,
    hw: usize,
    groups: usize,
    eps: f32,
    fuse_silu: bool,
) -> Vec<f32> {
    assert_eq!(
        channels % groups,
        0,
        "group_norm: {groups} groups, {channels} channels"
    );
    let cpg = channels / groups;
    let count = cpg * hw;
    let mut out = vec![0.0f32; n * channels * hw];
    // One iteration per workgroup of the kernel.
    for ng in 0..n * groups {
        let base = ng * count;
        let vals = &x[base..base + count];
        let mean = vals.iter().map(|&v| v as f64).sum::<f64>() / count as f64;
        let var = vals
            .iter()
            .map(|&v| (v as f64 - mean) * (v as f64 - mean))
            .sum::<f64>()
            / count as f64;
        let rstd = 1.0 / (var + eps as f64).sqrt();
        let c0 = (ng % groups) * cpg;
        for j in 0..count {
            let c = c0 + j / hw;
            let mut y = ((vals[j] as f64 - mean) * rstd) as f32 * gamma[c] + beta[c];
            if fuse_silu {
                y = silu(y);
            }
            out[base + j] = y;
        }
    }
    out
}
