//! LayerNorm on the GPU (`shaders/layernorm.wgsl`), with the ViT's optional adaLN modulation fused in.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of `layernorm.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LayerNormParams {
    /// Rows to normalise.
    pub rows: u32,
    /// Values per row.
    pub dim: u32,
    /// Added to the variance.
    pub eps: f32,
    /// 1 when the modulation is applied.
    pub modulate: u32,
    /// Rows sharing one shift/scale vector.
    pub rows_per_group: u32,
    /// Elements between consecutive groups' vectors in `ada`.
    pub stride: u32,
    /// Element offset of group 0's shift in `ada`.
    pub shift_off: u32,
    /// Element offset of group 0's scale in `ada`.
    pub scale_off: u32,
}
check_params!(
    layernorm::main,
    LayerNormParams {
        rows,
        dim,
        eps,
        modulate,
        rows_per_group,
        stride,
        shift_off,
        scale_off
    }
);

/// adaLN modulation `y * (1 + scale) + shift` read from the `[groups, 4*dim]` adaLN output: group `g`
/// (rows `g*rows_per_group ..`) uses `ada[shift_offset + g*stride ..][..dim]` and
/// `ada[scale_offset + g*stride ..][..dim]`. Offsets are in elements, so no descriptor alignment applies.
#[derive(Debug, Clone, Copy)]
pub struct Modulation<'a> {
    /// The tensor holding shift and scale vectors.
    pub ada: &'a Tensor,
    /// Element offset of group 0's shift.
    pub shift_offset: usize,
    /// Element offset of group 0's scale.
    pub scale_offset: usize,
    /// Rows per group (tokens per view).
    pub rows_per_group: usize,
    /// Elements between consecutive groups' vectors.
    pub stride: usize,
}

fn u32_of(what: &str, v: usize) -> Result<u32> {
    u32::try_from(v).map_err(|_| Error::OverBudget(format!("layernorm: {what} = {v} exceeds u32")))
}

/// Records LayerNorm over the last dimension of `x` (`[.., dim]`) into `out` (same element count):
/// `(x - mean)/sqrt(var + eps) * gamma + beta` (biased variance), then the optional modulation.
pub fn layernorm<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    gamma: &'a Tensor,
    beta: &'a Tensor,
    eps: f32,
    modulation: Option<Modulation<'a>>,
    out: &'a Tensor,
) -> Result<()> {
    let dim = x.shape.last().copied().unwrap_or(0);
    if dim == 0 || gamma.numel() != dim || beta.numel() != dim || out.numel() != x.numel() {
        return Err(Error::internal(format!(
            "layernorm: shapes x {:?}, gamma {:?}, beta {:?}, out {:?} do not agree",
            x.shape, gamma.shape, beta.shape, out.shape
        )));
    }
    let rows = x.numel() / dim;
    let (ada, params_mod) = match modulation {
        Some(m) => {
            let groups = rows.div_ceil(m.rows_per_group.max(1));
            let need = m.shift_offset.max(m.scale_offset) + (groups - 1) * m.stride + dim;
            if m.rows_per_group == 0 || need > m.ada.numel() {
                return Err(Error::internal(format!(
                    "layernorm: modulation of {rows} rows x {dim} in groups of {} (stride {}, offsets {}/{}) \
                     needs {need} values, ada {:?} has {}",
                    m.rows_per_group,
                    m.stride,
                    m.shift_offset,
                    m.scale_offset,
                    m.ada.shape,
                    m.ada.numel()
                )));
            }
            (
                m.ada,
                [
                    1,
                    u32_of("rows_per_group", m.rows_per_group)?,
                    u32_of("stride", m.stride)?,
                    u32_of("shift_offset", m.shift_offset)?,
                    u32_of("scale_offset", m.scale_offset)?,
                ],
            )
        }
        // The kernel never reads `ada` unmodulated; gamma stands in for the binding.
        None => (gamma, [0, 1, 0, 0, 0]),
    };
    let params = LayerNormParams {
        rows: u32_of("rows", rows)?,
        dim: u32_of("dim", dim)?,
        eps,
        modulate: params_mod[0],
        rows_per_group: params_mod[1],
        stride: params_mod[2],
        shift_off: params_mod[3],
        scale_off: params_mod[4],
    };
    u32_of("elements", x.numel())?;
    let max = rec.gpu().info().limits.max_compute_work_group_count;
    let groups = super::groups_for(rows as u64, 1, max)?;
    rec.dispatch_groups(
        &kernel_def!(layernorm::main),
        &[
            x.buf.all(),
            gamma.buf.all(),
            beta.buf.all(),
            ada.buf.all(),
            out.buf.all(),
        ],
        &params,
        groups,
    )
}
