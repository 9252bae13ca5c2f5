//! Host side of `shaders/grid_field.wgsl`: the replay field on the GPU.

use crate::field::GridSpec;
use crate::field::{DeviceField, FieldSample, N_CUBE_WEIGHTS};
use crate::gpu::{Buffer, BufferSlice, Gpu, Recorder};
use crate::{check_params, kernel_def, Error, Result};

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

/// The replay tables on the device.
pub struct DeviceGridField {
    grid: GridSpec,
    table: Buffer,
    weights: Option<Buffer>,
}

impl DeviceGridField {
    /// Uploads `samples` (one per vertex of `grid`) and `weights` (one row per cube, or empty for zeros).
    pub fn new(
        gpu: &Gpu,
        grid: GridSpec,
        samples: &[FieldSample],
        weights: &[[f32; N_CUBE_WEIGHTS]],
    ) -> Result<Self> {
        let table = gpu.buffer_from("grid field samples", samples)?;
        let weights = if weights.is_empty() {
            None
        } else {
            Some(gpu.buffer_from("grid field weights", weights)?)
        };
        Ok(DeviceGridField {
            grid,
            table,
            weights,
        })
    }

    fn params(&self, count: u32) -> GridFieldParams {
        GridFieldParams {
            count,
            res_x: self.grid.res[0],
            res_y: self.grid.res[1],
            res_z: self.grid.res[2],
            scale_x: self.grid.scale[0],
            scale_y: self.grid.scale[1],
            scale_z: self.grid.scale[2],
            _p0: 0,
        }
    }
}

impl DeviceField for DeviceGridField {
    fn record_points<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        points: BufferSlice<'a>,
        samples: BufferSlice<'a>,
        count: u32,
    ) -> Result<()> {
        rec.dispatch(
            &kernel_def!(grid_field::eval_points),
            &[points, samples, self.table.all()],
            &self.params(count),
            count as u64,
        )
    }

    fn record_cube_weights<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        grid: &GridSpec,
        cubes: BufferSlice<'a>,
        weights: &'a Buffer,
        count: u32,
    ) -> Result<()> {
        if *grid != self.grid {
            return Err(Error::invalid(format!(
                "the replay field holds weights for grid {:?}, extraction asked for {:?}",
                self.grid.res, grid.res
            )));
        }
        match &self.weights {
            Some(table) => rec.dispatch(
                &kernel_def!(grid_field::cube_weights),
                &[cubes, weights.all(), table.all()],
                &self.params(count),
                count as u64,
            ),
            None => {
                rec.fill(weights, 0);
                Ok(())
            }
        }
    }
}
