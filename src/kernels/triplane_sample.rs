//! Triplane feature sampling on the GPU (`shaders/triplane_sample.wgsl`): the field decoder's input.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `triplane_sample.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TriplaneSampleParams {
    /// Points.
    pub m: u32,
    /// Channels per plane.
    pub c: u32,
    /// Plane resolution.
    pub r: u32,
    /// Padding.
    pub _p0: u32,
}
check_params!(triplane_sample::main, TriplaneSampleParams { m, c, r, _p0 });

/// Records `out [m, 3c]` = bilinear features of `planes` (`[3, c, r, r]`, or `[1, 3, c, r, r]`) at
/// `points [m, 3]` (zero padding, align_corners=False). A call binds `out` whole, so callers split large
/// point sets into chunks within the device's binding limit.
pub fn triplane_sample<'a>(
    rec: &mut Recorder<'a>,
    planes: &'a Tensor,
    points: &'a Tensor,
    out: &'a Tensor,
) -> Result<()> {
    let bad = || {
        Error::internal(format!(
            "triplane_sample: shapes planes {:?}, points {:?}, out {:?} do not agree \
             (want [3,c,r,r], [m,3], [m,3c])",
            planes.shape, points.shape, out.shape
        ))
    };
    let dims = planes.shape.as_slice();
    let (&[3, c, r, r2], lead) = (
        &dims[dims.len().saturating_sub(4)..],
        &dims[..dims.len().saturating_sub(4)],
    ) else {
        return Err(bad());
    };
    let &[m, 3] = points.shape.as_slice() else {
        return Err(bad());
    };
    if r != r2 || c == 0 || r == 0 || lead.iter().any(|&v| v != 1) || out.shape != [m, 3 * c] {
        return Err(bad());
    }
    let to32 = |v: usize| {
        u32::try_from(v).map_err(|_| Error::OverBudget(format!("triplane_sample: {v} exceeds u32")))
    };
    to32(out.numel())?;
    to32(planes.numel())?;
    let params = TriplaneSampleParams {
        m: to32(m)?,
        c: to32(c)?,
        r: to32(r)?,
        _p0: 0,
    };
    rec.dispatch(
        &kernel_def!(triplane_sample::main),
        &[planes.buf.all(), points.buf.all(), out.buf.all()],
        &params,
        out.numel() as u64,
    )
}

/// Like [`triplane_sample`] for the first `m` rows of scratch buffers: `points` holds at least `[m, 3]`,
/// `out` at least `[m, 3c]` (the field decoder reuses one pair of buffers for every sub-batch).
pub fn triplane_sample_rows<'a>(
    rec: &mut Recorder<'a>,
    planes: &'a Tensor,
    points: &'a crate::gpu::Buffer,
    out: &'a crate::gpu::Buffer,
    m: usize,
) -> Result<()> {
    let dims = planes.shape.as_slice();
    let &[3, c, r, r2] = &dims[dims.len().saturating_sub(4)..] else {
        return Err(Error::internal(format!(
            "triplane_sample_rows: planes {:?} are not [3,c,r,r]",
            planes.shape
        )));
    };
    let n_out = m * 3 * c;
    if r != r2
        || c == 0
        || r == 0
        || points.size() < (m * 12) as u64
        || out.size() < (n_out * 4) as u64
    {
        return Err(Error::internal(format!(
            "triplane_sample_rows: {m} rows of planes {:?} do not fit points '{}' ({} bytes) or out '{}' \
             ({} bytes)",
            planes.shape,
            points.name(),
            points.size(),
            out.name(),
            out.size()
        )));
    }
    let to32 = |v: usize| {
        u32::try_from(v).map_err(|_| Error::OverBudget(format!("triplane_sample: {v} exceeds u32")))
    };
    to32(n_out)?;
    let params = TriplaneSampleParams {
        m: to32(m)?,
        c: to32(c)?,
        r: to32(r)?,
        _p0: 0,
    };
    rec.dispatch(
        &kernel_def!(triplane_sample::main),
        &[planes.buf.all(), points.all(), out.all()],
        &params,
        n_out as u64,
    )
}
