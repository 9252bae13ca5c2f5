//! Elementwise sum on the GPU (`shaders/add.wgsl`): residual connections and position embeddings.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `add.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AddParams {
    /// Number of values.
    pub n: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
    /// Padding.
    pub _p2: u32,
}
check_params!(add::main, AddParams { n, _p0, _p1, _p2 });

/// Records `out = a + b` elementwise. All three must have the same element count (shapes may differ, e.g.
/// `[1, t, d]` and `[t, d]`). `out` may be `a` or `b` (in-place residual add).
pub fn add<'a>(
    rec: &mut Recorder<'a>,
    a: &'a Tensor,
    b: &'a Tensor,
    out: &'a Tensor,
) -> Result<()> {
    let n = a.numel();
    if b.numel() != n || out.numel() != n {
        return Err(Error::internal(format!(
            "add: element counts differ: a {:?}, b {:?}, out {:?}",
            a.shape, b.shape, out.shape
        )));
    }
    let n32 = u32::try_from(n)
        .map_err(|_| Error::OverBudget(format!("add: {n} values exceed u32 indexing")))?;
    let params = AddParams {
        n: n32,
        _p0: 0,
        _p1: 0,
        _p2: 0,
    };
    rec.dispatch(
        &kernel_def!(add::main),
        &[a.buf.all(), b.buf.all(), out.buf.all()],
        &params,
        n as u64,
    )
}
