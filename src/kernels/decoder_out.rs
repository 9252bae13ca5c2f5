//! Host side of `shaders/decoder_out.wgsl`: the triplane decoder's output transforms (CPU reference
//! [`cpu::decoder_out`](super::cpu::decoder_out)).

use crate::gpu::{Buffer, BufferSlice, Recorder};
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of both entry points.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct DecoderOutParams {
    /// Rows of this dispatch.
    pub count: u32,
    /// Index of the first output row (and, for weights, of the first cube id).
    pub base: u32,
    /// Cubes of the grid (weights only): ids at or past it get zero weights.
    pub n_cubes: u32,
    /// `1 / (4 * grid_res_z)` (samples only).
    pub deformation_scale: f32,
}
check_params!(
    decoder_out::samples_main,
    DecoderOutParams {
        count,
        base,
        n_cubes,
        deformation_scale
    }
);
check_params!(
    decoder_out::weights_main,
    DecoderOutParams {
        count,
        base,
        n_cubes
    }
);

/// Records the sample transforms of `count` rows of `heads` (`[count, 11]` from offset 0) into
/// [`FieldSample`](crate::kernels::FieldSample)s `base..base + count` of `samples`.
pub fn record_samples<'a>(
    rec: &mut Recorder<'a>,
    heads: &'a Buffer,
    samples: BufferSlice<'a>,
    base: u32,
    count: u32,
    deformation_scale: f32,
) -> Result<()> {
    let need_h = u64::from(count) * 11 * 4;
    let need_s = (u64::from(base) + u64::from(count)) * 48;
    if heads.size() < need_h || samples.size < need_s {
        return Err(Error::internal(format!(
            "decoder_out samples: {count} rows from {base} need {need_h} head bytes ('{}' has {}) and \
             {need_s} sample bytes ('{}' slice has {})",
            heads.name(),
            heads.size(),
            samples.buffer.name(),
            samples.size
        )));
    }
    let p = DecoderOutParams {
        count,
        base,
        n_cubes: 0,
        deformation_scale,
    };
    rec.dispatch(
        &kernel_def!(decoder_out::samples_main),
        &[heads.all(), samples],
        &p,
        u64::from(count),
    )
}

/// Records `weights[base + i] = 0.1 * raw[i]` (21 values per row, zero for ids in `cubes` at or past
/// `n_cubes`) for `count` rows.
pub fn record_weights<'a>(
    rec: &mut Recorder<'a>,
    raw: &'a Buffer,
    cubes: BufferSlice<'a>,
    weights: &'a Buffer,
    base: u32,
    count: u32,
    n_cubes: u32,
) -> Result<()> {
    let end = u64::from(base) + u64::from(count);
    if raw.size() < u64::from(count) * 84 || cubes.size < end * 4 || weights.size() < end * 84 {
        return Err(Error::internal(format!(
            "decoder_out weights: {count} rows from {base} do not fit raw '{}' ({} bytes), cubes '{}' ({} \
             bytes) or weights '{}' ({} bytes)",
            raw.name(),
            raw.size(),
            cubes.buffer.name(),
            cubes.size,
            weights.name(),
            weights.size()
        )));
    }
    let p = DecoderOutParams {
        count,
        base,
        n_cubes,
        deformation_scale: 0.0,
    };
    rec.dispatch(
        &kernel_def!(decoder_out::weights_main),
        &[raw.all(), cubes, weights.all()],
        &p,
        u64::from(count) * 21,
    )
}
