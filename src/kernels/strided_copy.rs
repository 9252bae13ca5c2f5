//! Strided copy of a 4-D block on the GPU (`shaders/strided_copy.wgsl`): the axis swaps, concatenations and
//! slices of the diffusion UNet (joint colour/normal attention pairs rows `r` and `r + n/2`; row-wise multi-view
//! attention regroups `(b v) (h w) c -> (b h) (v w) c`; the up blocks concatenate skips on channels).

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::kernels::cpu::strided_copy::CopyLayout;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `strided_copy.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct StridedCopyParams {
    /// Values copied (`e0*e1*e2*e3`).
    pub n: u32,
    /// Extent of axis 1.
    pub e1: u32,
    /// Extent of axis 2.
    pub e2: u32,
    /// Extent of axis 3 (contiguous on both sides).
    pub e3: u32,
    /// Source stride of axis 0.
    pub s0: u32,
    /// Source stride of axis 1.
    pub s1: u32,
    /// Source stride of axis 2.
    pub s2: u32,
    /// Source element offset.
    pub src_off: u32,
    /// Destination stride of axis 0.
    pub t0: u32,
    /// Destination stride of axis 1.
    pub t1: u32,
    /// Destination stride of axis 2.
    pub t2: u32,
    /// Destination element offset.
    pub dst_off: u32,
}
check_params!(
    strided_copy::main,
    StridedCopyParams {
        n,
        e1,
        e2,
        e3,
        s0,
        s1,
        s2,
        src_off,
        t0,
        t1,
        t2,
        dst_off
    }
);

fn u32_of(what: &str, v: usize) -> Result<u32> {
    u32::try_from(v)
        .map_err(|_| Error::OverBudget(format!("strided_copy: {what} = {v} exceeds u32 indexing")))
}

/// Records the copy `l` from `x` into `out` (different tensors). Checks that every addressed element lies
/// inside both tensors, naming the layout; an empty block records nothing.
pub fn strided_copy<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    out: &'a Tensor,
    l: &CopyLayout,
) -> Result<()> {
    let n = l.count();
    if n == 0 {
        return Ok(());
    }
    let (src_end, dst_end) = (l.src_span(), l.dst_span());
    if src_end > x.numel() || dst_end > out.numel() {
        return Err(Error::internal(format!(
            "strided_copy {l:?}: addresses {src_end} values of x {:?} and {dst_end} of out {:?}",
            x.shape, out.shape
        )));
    }
    u32_of("source span", src_end)?;
    u32_of("destination span", dst_end)?;
    let p = StridedCopyParams {
        n: u32_of("count", n)?,
        e1: l.extent[1] as u32,
        e2: l.extent[2] as u32,
        e3: l.extent[3] as u32,
        s0: l.src_stride[0] as u32,
        s1: l.src_stride[1] as u32,
        s2: l.src_stride[2] as u32,
        src_off: l.src_off as u32,
        t0: l.dst_stride[0] as u32,
        t1: l.dst_stride[1] as u32,
        t2: l.dst_stride[2] as u32,
        dst_off: l.dst_off as u32,
    };
    rec.dispatch(
        &kernel_def!(strided_copy::main),
        &[x.buf.all(), out.buf.all()],
        &p,
        n as u64,
    )
}
