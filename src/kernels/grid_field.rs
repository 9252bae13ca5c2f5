//! Host side of `shaders/grid_field.wgsl`: the replay field's lookups on the GPU (CPU reference:
//! [`super::cpu::grid_field`]; the field source is [`crate::field::replay::GridField`]).

use crate::gpu::{Buffer, BufferSlice, Recorder};
use crate::{check_params, kernel_def, Result};

/// Push constants of both entry points.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GridFieldParams {
    /// Items of this dispatch.
    pub count: u32,
    /// Replay grid cubes along x.
    pub res_x: u32,
    /// Replay grid cubes along y.
    pub res_y: u32,
    /// Replay grid cubes along z.
    pub res_z: u32,
    /// Replay grid box size along x.
    pub scale_x: f32,
    /// Replay grid box size along y.
    pub scale_y: f32,
    /// Replay grid box size along z.
    pub scale_z: f32,
    /// Padding.
    pub _p0: u32,
}
check_params!(
    grid_field::eval_points,
    GridFieldParams {
        count,
        res_x,
        res_y,
        res_z,
        scale_x,
        scale_y,
        scale_z,
        _p0
    }
);
check_params!(grid_field::cube_weights, GridFieldParams { count });

impl GridFieldParams {
    /// Parameters for `count` items of a replay grid of `res` cubes over a box of `scale`.
    pub fn new(count: u32, res: [u32; 3], scale: [f32; 3]) -> GridFieldParams {
        GridFieldParams {
            count,
            res_x: res[0],
            res_y: res[1],
            res_z: res[2],
            scale_x: scale[0],
            scale_y: scale[1],
            scale_z: scale[2],
            _p0: 0,
        }
    }
}

/// Records `eval_points`: the samples of `params.count` points (vec4, xyz used) looked up in `table` (one
/// [`FieldSample`](crate::kernels::FieldSample) per lattice vertex).
pub fn record_eval_points<'a>(
    rec: &mut Recorder<'a>,
    params: &GridFieldParams,
    points: BufferSlice<'a>,
    samples: BufferSlice<'a>,
    table: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(grid_field::eval_points),
        &[points, samples, table.all()],
        params,
        params.count as u64,
    )
}

/// Records `cube_weights`: rows of `table` (21 raw weights per cube) for the `params.count` cube ids in
/// `cubes` into `weights`.
pub fn record_cube_weights<'a>(
    rec: &mut Recorder<'a>,
    params: &GridFieldParams,
    cubes: BufferSlice<'a>,
    weights: &'a Buffer,
    table: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(grid_field::cube_weights),
        &[cubes, weights.all(), table.all()],
        params,
        params.count as u64,
    )
}
