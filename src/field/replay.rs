//! A field that replays precomputed lattice samples (golden data, cached decoder output).

use super::{ColourSpace, DeviceField, Field, FieldSample, GridSpec, N_CUBE_WEIGHTS};
use crate::gpu::{Buffer, BufferSlice, Gpu, Recorder};
use crate::kernels::cpu::grid_field as cpu;
use crate::kernels::grid_field::{self as kernel, GridFieldParams};
use crate::{Error, Result};

/// Per-vertex samples and per-cube raw weights of one [`GridSpec`], served as a [`Field`].
///
/// Points are expected to be lattice points of the field's own grid: each query point is answered with the
/// sample of its nearest lattice vertex (clamped to the lattice), so off-lattice queries get a
/// nearest-neighbour answer, not an interpolation.
#[derive(Debug, Clone)]
pub struct GridField {
    grid: GridSpec,
    samples: Vec<FieldSample>,
    weights: Vec<[f32; N_CUBE_WEIGHTS]>,
}

impl GridField {
    /// Builds the field; `samples` has one entry per vertex and `weights` one row per cube of `grid`
    /// (an empty `weights` means "no learned weights": every cube gets zeros).
    pub fn new(
        grid: GridSpec,
        samples: Vec<FieldSample>,
        weights: Vec<[f32; N_CUBE_WEIGHTS]>,
    ) -> Result<Self> {
        grid.validate()?;
        if samples.len() as u64 != grid.n_vertices() {
            return Err(Error::invalid(format!(
                "GridField: grid {:?} has {} vertices but got {} samples",
                grid.res,
                grid.n_vertices(),
                samples.len()
            )));
        }
        if !weights.is_empty() && weights.len() as u64 != grid.n_cubes() {
            return Err(Error::invalid(format!(
                "GridField: grid {:?} has {} cubes but got {} weight rows",
                grid.res,
                grid.n_cubes(),
                weights.len()
            )));
        }
        Ok(GridField {
            grid,
            samples,
            weights,
        })
    }

    /// The grid the samples belong to.
    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    /// The samples in vertex order.
    pub fn samples(&self) -> &[FieldSample] {
        &self.samples
    }

    /// Nearest lattice coordinate of model-frame point `p` (clamped to the lattice), as the kernel finds it.
    pub fn nearest_vertex(&self, p: [f32; 3]) -> [u32; 3] {
        std::array::from_fn(|a| cpu::nearest(p[a], self.grid.res[a], self.grid.scale[a]))
    }

    fn params(&self, count: u32) -> GridFieldParams {
        GridFieldParams::new(count, self.grid.res, self.grid.scale)
    }
}

impl Field for GridField {
    fn name(&self) -> &str {
        "grid"
    }

    /// The network's rgb head outputs sRGB values.
    fn colour_space(&self) -> ColourSpace {
        ColourSpace::Srgb
    }

    /// Answers each point with its nearest lattice vertex's sample; extra entries of the longer slice are
    /// left untouched.
    fn eval_points_cpu(&self, points: &[[f32; 3]], out: &mut [FieldSample]) {
        cpu::eval_points(&self.params(0), points, &self.samples, out);
    }

    /// Looks cubes up by linear index in the field's own grid; cubes outside it (or a field without
    /// weights) get zeros, i.e. plain dual-marching-cubes weights. `grid` is expected to equal
    /// [`GridField::grid`].
    fn cube_weights_cpu(&self, _grid: &GridSpec, cubes: &[u32], out: &mut [[f32; N_CUBE_WEIGHTS]]) {
        cpu::cube_weights(&self.params(0), cubes, &self.weights, out);
    }

    fn device<'f>(&'f self, gpu: &Gpu) -> Result<Box<dyn DeviceField + 'f>> {
        Ok(Box::new(DeviceGridField::new(
            gpu,
            self.grid,
            &self.samples,
            &self.weights,
        )?))
    }
}

/// The replay tables on the device.
struct DeviceGridField {
    grid: GridSpec,
    table: Buffer,
    weights: Option<Buffer>,
}

impl DeviceGridField {
    /// Uploads `samples` (one per vertex of `grid`) and `weights` (one row per cube, or empty for zeros).
    fn new(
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
        GridFieldParams::new(count, self.grid.res, self.grid.scale)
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
        kernel::record_eval_points(rec, &self.params(count), points, samples, &self.table)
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
            Some(table) => {
                kernel::record_cube_weights(rec, &self.params(count), cubes, weights, table)
            }
            None => {
                rec.fill(weights, 0);
                Ok(())
            }
        }
    }
}
