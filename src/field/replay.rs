//! A field that replays precomputed lattice samples (golden data, cached decoder output).

use crate::field::GridSpec;
use crate::field::{Field, FieldSample, N_CUBE_WEIGHTS};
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

    /// Nearest lattice coordinate of model-frame point `p` (clamped to the lattice).
    pub fn nearest_vertex(&self, p: [f32; 3]) -> [u32; 3] {
        std::array::from_fn(|a| {
            let res = self.grid.res[a];
            let t = (p[a] / self.grid.scale[a] + 0.5) * res as f32;
            // NaN maps to 0 through the saturating cast.
            t.round().clamp(0.0, res as f32) as u32
        })
    }
}

impl Field for GridField {
    fn name(&self) -> &str {
        "grid"
    }

    /// Answers each point with its nearest lattice vertex's sample; extra entries of the longer slice are
    /// left untouched.
    fn eval_points_cpu(&self, points: &[[f32; 3]], out: &mut [FieldSample]) {
        for (p, o) in points.iter().zip(out.iter_mut()) {
            let v = self.grid.vertex_index(self.nearest_vertex(*p));
            *o = self.samples[v as usize];
        }
    }

    /// Looks cubes up by linear index in the field's own grid; cubes outside it (or a field without
    /// weights) get zeros, i.e. plain dual-marching-cubes weights. `grid` is expected to equal
    /// [`GridField::grid`].
    fn cube_weights_cpu(&self, _grid: &GridSpec, cubes: &[u32], out: &mut [[f32; N_CUBE_WEIGHTS]]) {
        for (&c, o) in cubes.iter().zip(out.iter_mut()) {
            *o = self
                .weights
                .get(c as usize)
                .copied()
                .unwrap_or([0.0; N_CUBE_WEIGHTS]);
        }
    }

    fn device<'f>(
        &'f self,
        gpu: &crate::gpu::Gpu,
    ) -> crate::Result<Box<dyn crate::field::DeviceField + 'f>> {
        Ok(Box::new(crate::kernels::grid_field::DeviceGridField::new(
            gpu,
            self.grid,
            &self.samples,
            &self.weights,
        )?))
    }
}
