//! Host side of `shaders/field_points.wgsl`: packs field query points, or the corners of grid cubes, into
//! the `[m, 3]` layout `triplane_sample` reads (CPU reference [`cpu::field_points`](super::cpu::field_points)).

use crate::gpu::{Buffer, BufferSlice, Recorder};
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of both entry points.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FieldPointsParams {
    /// Points (pack) or cubes (cube_corners) of this dispatch.
    pub count: u32,
    /// Index of the first point or cube id read.
    pub base: u32,
    /// Grid cubes along x.
    pub res_x: u32,
    /// Grid cubes along y.
    pub res_y: u32,
    /// Grid cubes along z.
    pub res_z: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
    /// Padding.
    pub _p2: u32,
}
check_params!(field_points::pack, FieldPointsParams { count, base });
check_params!(
    field_points::cube_corners,
    FieldPointsParams {
        count,
        base,
        res_x,
        res_y,
        res_z,
        _p0,
        _p1,
        _p2
    }
);

/// Records `out[i] = points[base + i].xyz` for `count` points (vec4 each) into `out` (`[count, 3]`).
pub fn record_pack<'a>(
    rec: &mut Recorder<'a>,
    points: BufferSlice<'a>,
    out: &'a Buffer,
    base: u32,
    count: u32,
) -> Result<()> {
    let end = u64::from(base) + u64::from(count);
    if points.size < end * 16 || out.size() < u64::from(count) * 12 {
        return Err(Error::internal(format!(
            "field_points pack: {count} points from {base} do not fit points '{}' ({} bytes) or out '{}' \
             ({} bytes)",
            points.buffer.name(),
            points.size,
            out.name(),
            out.size()
        )));
    }
    let p = FieldPointsParams {
        count,
        base,
        ..Default::default()
    };
    rec.dispatch(
        &kernel_def!(field_points::pack),
        &[points, out.all()],
        &p,
        u64::from(count),
    )
}

/// Records the 8 corner positions of cubes `cubes[base..base + count]` of a grid of `res` cubes per axis
/// into `out` (`[8 * count, 3]`); `axes` holds the grid's axis coordinates, x then y then z.
#[allow(clippy::too_many_arguments)]
pub fn record_cube_corners<'a>(
    rec: &mut Recorder<'a>,
    res: [u32; 3],
    cubes: BufferSlice<'a>,
    axes: &'a Buffer,
    out: &'a Buffer,
    base: u32,
    count: u32,
) -> Result<()> {
    if res.iter().map(|&r| u64::from(r)).product::<u64>() > u64::from(u32::MAX) {
        return Err(Error::OverBudget(format!(
            "field_points: grid {res:?} has more cubes than u32 ids address"
        )));
    }
    let end = u64::from(base) + u64::from(count);
    let n_axes: u64 = res.iter().map(|&r| u64::from(r) + 1).sum();
    if cubes.size < end * 4 || out.size() < u64::from(count) * 96 || axes.size() < n_axes * 4 {
        return Err(Error::internal(format!(
            "field_points cube_corners: {count} cubes from {base} do not fit cubes '{}' ({} bytes), out \
             '{}' ({} bytes) or axes '{}' ({} bytes)",
            cubes.buffer.name(),
            cubes.size,
            out.name(),
            out.size(),
            axes.name(),
            axes.size()
        )));
    }
    let p = FieldPointsParams {
        count,
        base,
        res_x: res[0],
        res_y: res[1],
        res_z: res[2],
        ..Default::default()
    };
    rec.dispatch(
        &kernel_def!(field_points::cube_corners),
        &[cubes, axes.all(), out.all()],
        &p,
        u64::from(count) * 8,
    )
}
