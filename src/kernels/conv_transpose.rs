//! The triplane upsampler on the GPU (`shaders/conv_transpose.wgsl`): ConvTranspose2d with kernel 2 and
//! stride 2 from channels-last transformer tokens to channel-major planes.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Largest input channel count the kernel's workgroup memory holds.
pub const MAX_CIN: usize = 2048;

/// Push constants of `conv_transpose.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ConvTransposeParams {
    /// Tokens over all images.
    pub total: u32,
    /// Input height (tokens per column).
    pub h: u32,
    /// Input width (tokens per row).
    pub w: u32,
    /// Input channels.
    pub cin: u32,
    /// Output channels.
    pub cout: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
    /// Padding.
    pub _p2: u32,
}
check_params!(
    conv_transpose::main,
    ConvTransposeParams {
        total,
        h,
        w,
        cin,
        cout,
        _p0,
        _p1,
        _p2
    }
);

/// Records `out [n, cout, 2h, 2w] = ConvTranspose2d(x)` for `x [n, h*w, cin]` (token = y*w + x),
/// `weight [cin, cout, 2, 2]` (PyTorch layout), `bias [cout]`; h and w are read from `out`'s shape.
pub fn conv_transpose2x2<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    weight: &'a Tensor,
    bias: &'a Tensor,
    out: &'a Tensor,
) -> Result<()> {
    let bad = || {
        Error::internal(format!(
            "conv_transpose: shapes x {:?}, weight {:?}, bias {:?}, out {:?} do not agree \
             (want [n,h*w,cin] with cin <= {MAX_CIN}, [cin,cout,2,2], [cout], [n,cout,2h,2w])",
            x.shape, weight.shape, bias.shape, out.shape
        ))
    };
    let (&[n, hw, cin], &[cin2, cout, 2, 2], &[n2, cout2, oh, ow]) = (
        x.shape.as_slice(),
        weight.shape.as_slice(),
        out.shape.as_slice(),
    ) else {
        return Err(bad());
    };
    let (h, w) = (oh / 2, ow / 2);
    if cin != cin2
        || cin == 0
        || cin > MAX_CIN
        || n != n2
        || cout != cout2
        || oh % 2 != 0
        || ow % 2 != 0
        || h * w != hw
        || bias.numel() != cout
    {
        return Err(bad());
    }
    let to32 = |v: usize| {
        u32::try_from(v).map_err(|_| Error::OverBudget(format!("conv_transpose: {v} exceeds u32")))
    };
    to32(x.numel())?;
    to32(out.numel())?;
    to32(weight.numel())?;
    let params = ConvTransposeParams {
        total: to32(n * hw)?,
        h: to32(h)?,
        w: to32(w)?,
        cin: to32(cin)?,
        cout: to32(cout)?,
        _p0: 0,
        _p1: 0,
        _p2: 0,
    };
    let max = rec.gpu().info().limits.max_compute_work_group_count;
    let groups = super::groups_for((n * hw) as u64, 1, max)?;
    rec.dispatch_groups(
        &kernel_def!(conv_transpose::main),
        &[x.buf.all(), weight.buf.all(), bias.buf.all(), out.buf.all()],
        &params,
        groups,
    )
}
