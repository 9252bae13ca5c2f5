//! Elementwise activation on the GPU (`shaders/unary.wgsl`), for activations no matmul epilogue absorbs.

use super::Act;
use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `unary.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct UnaryParams {
    /// Number of values.
    pub n: u32,
    /// [`Act`] as its `u32` value.
    pub act: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(unary::main, UnaryParams { n, act, _p0, _p1 });

/// Records `out = act(x)` elementwise; `x` and `out` need the same element count and may be the same tensor.
pub fn unary<'a>(rec: &mut Recorder<'a>, x: &'a Tensor, act: Act, out: &'a Tensor) -> Result<()> {
    let n = x.numel();
    if out.numel() != n {
        return Err(Error::internal(format!(
            "unary: element counts differ: x {:?}, out {:?}",
            x.shape, out.shape
        )));
    }
    let n32 = u32::try_from(n)
        .map_err(|_| Error::OverBudget(format!("unary: {n} values exceed u32 indexing")))?;
    let params = UnaryParams {
        n: n32,
        act: act as u32,
        _p0: 0,
        _p1: 0,
    };
    // Binding the same buffer twice (in place) is allowed: each invocation reads before it writes.
    rec.dispatch(
        &kernel_def!(unary::main),
        &[x.buf.all(), out.buf.all()],
        &params,
        n as u64,
    )
}
