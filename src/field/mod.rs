//! Semantic fields: what the extraction asks about space.
//!
//! A field answers, for batches of points, the signed distance (inside < 0), four semantic class
//! probabilities (0 hair, 1 face skin, 2 body skin, 3 cloth), a colour and a deformation offset; and, for
//! batches of cubes of a FlexiCubes grid, the 21 raw FlexiCubes weights (12 beta, 8 alpha, 1 gamma, before
//! the tanh/sigmoid normalisation). A field without learned weights returns zeros, which normalise to the
//! unit weights of plain dual marching cubes.

use crate::gpu::{Buffer, BufferSlice, Gpu, Recorder};
use crate::Result;

pub mod grid;
pub mod layer;
pub mod reference;
pub mod render;
pub mod replay;
pub mod triplane;

pub use crate::kernels::{
    FieldSample, CLASS_BODY, CLASS_CLOTH, CLASS_FACE, CLASS_HAIR, N_CLASSES, N_CUBE_WEIGHTS,
};
pub use grid::GridSpec;
pub use layer::Layer;
pub use reference::{ReferenceCharacter, ReferenceParams};
pub use replay::GridField;
pub use triplane::{TriplaneDecoder, TriplaneField};

/// A source of field values, evaluated on the CPU (reference) or recorded on the GPU.
pub trait Field: Send + Sync {
    /// Short name for logs and debug labels.
    fn name(&self) -> &str;

    /// Evaluates the field at `points` (model frame, z up) on the CPU.
    fn eval_points_cpu(&self, points: &[[f32; 3]], out: &mut [FieldSample]);

    /// Raw FlexiCubes weights for the cubes `cubes` (linear cube indices of `grid`) on the CPU.
    fn cube_weights_cpu(&self, grid: &GridSpec, cubes: &[u32], out: &mut [[f32; N_CUBE_WEIGHTS]]);

    /// The field's device-side resources on `gpu` (tables, weights), made once per extraction.
    fn device<'f>(&'f self, gpu: &Gpu) -> Result<Box<dyn DeviceField + 'f>>;
}

/// A field bound to a device: records its evaluation into a submission.
pub trait DeviceField {
    /// Records the evaluation of `count` points (`vec4<f32>` each, xyz used) from `points` into `samples`
    /// ([`FieldSample`] each). `count` never exceeds what the slices hold.
    fn record_points<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        points: BufferSlice<'a>,
        samples: BufferSlice<'a>,
        count: u32,
    ) -> Result<()>;

    /// Records the raw FlexiCubes weights of `count` cubes of `grid` (linear ids in `cubes`, u32 each) into
    /// `weights` ([`N_CUBE_WEIGHTS`] f32 per cube, the whole buffer may be written).
    fn record_cube_weights<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        grid: &GridSpec,
        cubes: BufferSlice<'a>,
        weights: &'a Buffer,
        count: u32,
    ) -> Result<()>;
}
