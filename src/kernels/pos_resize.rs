//! The ViT position-table resize on the GPU (`shaders/pos_resize.wgsl`): bicubic (A = -0.75,
//! align_corners=False) with HF's scale factor `(n + 0.1) / n0`, see [`cpu::pos_resize`](super::cpu::pos_resize).

use super::cpu::pos_resize::pos_resize_scale;
use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `pos_resize.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PosResizeParams {
    /// Source table side.
    pub n0: u32,
    /// Target table side.
    pub n: u32,
    /// Values per position.
    pub d: u32,
    /// Source coordinate scale, PyTorch's `(float)(1 / scale_factor)`.
    pub scale: f32,
    /// Element offset of the source table's first position.
    pub in_off: u32,
    /// Element offset of the output's first position.
    pub out_off: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(
    pos_resize::main,
    PosResizeParams {
        n0,
        n,
        d,
        scale,
        in_off,
        out_off,
        _p0,
        _p1
    }
);

fn square_side(rows: usize) -> Option<usize> {
    let s = (rows as f64).sqrt().round() as usize;
    (s * s == rows && s > 0).then_some(s)
}

/// Records the resize of the `n0 x n0` position table held in `table` (`[.., rows, d]`) from row
/// `table_row0` on, into `out` (`[.., rows', d]`) from row `out_row0` on; `n0` and `n` follow from the
/// row counts left after those first rows, which must be perfect squares. The first rows exist for the cls
/// slot of `[1, 1 + n0*n0, d]` tables: they are neither read nor written.
pub fn pos_resize<'a>(
    rec: &mut Recorder<'a>,
    table: &'a Tensor,
    table_row0: usize,
    out: &'a Tensor,
    out_row0: usize,
) -> Result<()> {
    let d = table.shape.last().copied().unwrap_or(0);
    let bad = || {
        Error::internal(format!(
            "pos_resize: table {:?} from row {table_row0} and out {:?} from row {out_row0} are not \
             square position tables of one width",
            table.shape, out.shape
        ))
    };
    if d == 0 || out.shape.last() != Some(&d) {
        return Err(bad());
    }
    let (rows_in, rows_out) = (table.numel() / d, out.numel() / d);
    let n0 = square_side(rows_in.checked_sub(table_row0).ok_or_else(bad)?).ok_or_else(bad)?;
    let n = square_side(rows_out.checked_sub(out_row0).ok_or_else(bad)?).ok_or_else(bad)?;
    let to32 = |v: usize| {
        u32::try_from(v).map_err(|_| Error::OverBudget(format!("pos_resize: {v} exceeds u32")))
    };
    to32(table.numel())?;
    to32(out.numel())?;
    let params = PosResizeParams {
        n0: to32(n0)?,
        n: to32(n)?,
        d: to32(d)?,
        scale: pos_resize_scale(n0, n),
        in_off: to32(table_row0 * d)?,
        out_off: to32(out_row0 * d)?,
        _p0: 0,
        _p1: 0,
    };
    rec.dispatch(
        &kernel_def!(pos_resize::main),
        &[table.buf.all(), out.buf.all()],
        &params,
        (n * n * d) as u64,
    )
}
