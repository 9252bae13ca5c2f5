//! GEGLU's activation on the GPU (`shaders/geglu.wgsl`): the gate of the UNet transformers' feed-forward.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `geglu.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GegluParams {
    /// Output values (`M * D`).
    pub n: u32,
    /// Output width `D` (half the input row).
    pub d: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(geglu::main, GegluParams { n, d, _p0, _p1 });

/// Records `out = a * gelu(gate)` with `a, gate = x.chunk(2, -1)` (diffusers `GEGLU` after its Linear):
/// `x` is `[.., 2D]` (leading dimensions flattened into M rows), `out` `[.., D]` with M rows. Exact (erf) GELU.
pub fn geglu<'a>(rec: &mut Recorder<'a>, x: &'a Tensor, out: &'a Tensor) -> Result<()> {
    let two_d = x.shape.last().copied().unwrap_or(0);
    let d = out.shape.last().copied().unwrap_or(0);
    if d == 0 || two_d != 2 * d || x.numel() != 2 * out.numel() {
        return Err(Error::internal(format!(
            "geglu: x {:?} is not [M, 2D] for out {:?} = [M, D]",
            x.shape, out.shape
        )));
    }
    let n = u32::try_from(out.numel())
        .ok()
        .filter(|_| u32::try_from(x.numel()).is_ok())
        .ok_or_else(|| Error::OverBudget(format!("geglu: x {:?} exceeds u32 indexing", x.shape)))?;
    let params = GegluParams {
        n,
        d: d as u32,
        _p0: 0,
        _p1: 0,
    };
    rec.dispatch(
        &kernel_def!(geglu::main),
        &[x.buf.all(), out.buf.all()],
        &params,
        n as u64,
    )
}
