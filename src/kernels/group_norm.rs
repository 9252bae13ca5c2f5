//! GroupNorm on the GPU (`shaders/group_norm.wgsl`), with the UNet's following SiLU optionally fused in.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `group_norm.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GroupNormParams {
    /// Batch times groups: one workgroup each.
    pub n_groups: u32,
    /// Channels per group.
    pub cpg: u32,
    /// Values per channel (`H * W`).
    pub hw: u32,
    /// Channels.
    pub channels: u32,
    /// Added to the variance.
    pub eps: f32,
    /// 1 when SiLU is applied to the output.
    pub silu: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(
    group_norm::main,
    GroupNormParams {
        n_groups,
        cpg,
        hw,
        channels,
        eps,
        silu,
        _p0,
        _p1
    }
);

/// Records GroupNorm of `x` (`[N, C, ..]`, NCHW contiguous: everything after `C` is one spatial axis) with
/// `groups` groups into `out` (same shape): per (n, group), `(x - mean) / sqrt(var + eps) * gamma[c] +
/// beta[c]` with the biased variance, as `torch.nn.GroupNorm`; then `SiLU` when `silu` is set.
/// `gamma`/`beta` are `[C]`. `groups` must divide `C`.
#[allow(clippy::too_many_arguments)]
pub fn group_norm<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    gamma: &'a Tensor,
    beta: &'a Tensor,
    groups: usize,
    eps: f32,
    silu: bool,
    out: &'a Tensor,
) -> Result<()> {
    let shapes = || {
        format!(
            "x {:?}, gamma {:?}, beta {:?}, out {:?}, {groups} groups",
            x.shape, gamma.shape, beta.shape, out.shape
        )
    };
    if x.shape.len() < 2 {
        return Err(Error::internal(format!(
            "group_norm: x needs [N, C, ..]: {}",
            shapes()
        )));
    }
    let (n, c) = (x.shape[0], x.shape[1]);
    let hw: usize = x.shape[2..].iter().product();
    if groups == 0 || c % groups != 0 {
        return Err(Error::invalid(format!(
            "group_norm: {groups} groups do not divide the channels: {}",
            shapes()
        )));
    }
    if gamma.numel() != c || beta.numel() != c || out.shape != x.shape || x.numel() == 0 {
        return Err(Error::internal(format!(
            "group_norm: shapes do not agree: {}",
            shapes()
        )));
    }
    let u32_of = |what: &str, v: usize| {
        u32::try_from(v).map_err(|_| {
            Error::OverBudget(format!(
                "group_norm: {what} = {v} exceeds u32: {}",
                shapes()
            ))
        })
    };
    u32_of("elements", x.numel())?;
    let params = GroupNormParams {
        n_groups: u32_of("n * groups", n * groups)?,
        cpg: u32_of("channels per group", c / groups)?,
        hw: u32_of("hw", hw)?,
        channels: u32_of("channels", c)?,
        eps,
        silu: silu as u32,
        _p0: 0,
        _p1: 0,
    };
    let max = rec.gpu().info().limits.max_compute_work_group_count;
    let wgs = super::groups_for((n * groups) as u64, 1, max)?;
    rec.dispatch_groups(
        &kernel_def!(group_norm::main),
        &[x.buf.all(), gamma.buf.all(), beta.buf.all(), out.buf.all()],
        &params,
        wgs,
    )
}
