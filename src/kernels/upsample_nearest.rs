//! Nearest x2 upsampling on the GPU (`shaders/upsample_nearest.wgsl`): the UNet's and VAE's upsamplers
//! before their convolution.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `upsample_nearest.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct UpsampleNearestParams {
    /// Output values (`N * C * 2H * 2W`).
    pub n_out: u32,
    /// Input height.
    pub h: u32,
    /// Input width.
    pub w: u32,
    /// Padding.
    pub _p0: u32,
}
check_params!(
    upsample_nearest::main,
    UpsampleNearestParams { n_out, h, w, _p0 }
);

/// Records `out = interpolate(x, scale_factor=2, mode="nearest")` for `x` `[N, C, H, W]` and `out`
/// `[N, C, 2H, 2W]`: every input value becomes a 2x2 block. Exact (a copy).
pub fn upsample_nearest<'a>(rec: &mut Recorder<'a>, x: &'a Tensor, out: &'a Tensor) -> Result<()> {
    let ok = x.shape.len() == 4
        && out.shape.len() == 4
        && out.shape[..2] == x.shape[..2]
        && out.shape[2] == 2 * x.shape[2]
        && out.shape[3] == 2 * x.shape[3];
    if !ok {
        return Err(Error::internal(format!(
            "upsample_nearest: x {:?} and out {:?} are not [N, C, H, W] and [N, C, 2H, 2W]",
            x.shape, out.shape
        )));
    }
    let n_out = u32::try_from(out.numel()).map_err(|_| {
        Error::OverBudget(format!(
            "upsample_nearest: out {:?} exceeds u32 indexing",
            out.shape
        ))
    })?;
    let params = UpsampleNearestParams {
        n_out,
        h: x.shape[2] as u32,
        w: x.shape[3] as u32,
        _p0: 0,
    };
    rec.dispatch(
        &kernel_def!(upsample_nearest::main),
        &[x.buf.all(), out.buf.all()],
        &params,
        n_out as u64,
    )
}
