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

/// How a field's colour channels are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColourSpace {
    /// Linear RGB (the analytic reference character).
    #[default]
    Linear,
    /// sRGB-encoded values in [0, 1] (the S-LRM network's rgb head is trained on sRGB images; the
    /// golden-grid replay field holds its outputs).
    Srgb,
}

impl ColourSpace {
    /// A colour channel of this space as linear RGB.
    pub fn to_linear(self, v: f32) -> f32 {
        match self {
            ColourSpace::Linear => v,
            ColourSpace::Srgb => srgb_to_linear(v),
        }
    }

    /// A colour channel of this space as an sRGB-encoded byte (for images).
    pub fn to_srgb8(self, v: f32) -> u8 {
        match self {
            ColourSpace::Linear => linear_to_srgb8(v),
            ColourSpace::Srgb => unit_to_u8(v),
        }
    }
}

/// [0, 1] to a byte, rounded; NaN is 0.
fn unit_to_u8(v: f32) -> u8 {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    (v * 255.0 + 0.5) as u8
}

/// sRGB encoding of a linear value in [0, 1] to 8 bits (IEC 61966-2-1); out-of-range values clamp, NaN
/// is 0.
pub fn linear_to_srgb8(v: f32) -> u8 {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let s = if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    unit_to_u8(s)
}

/// An sRGB-encoded value in [0, 1] to linear (IEC 61966-2-1); out-of-range values clamp, NaN is 0.
pub fn srgb_to_linear(s: f32) -> f32 {
    let s = if s.is_finite() {
        s.clamp(0.0, 1.0)
    } else {
        0.0
    };
    if s <= 0.040_45 {
        s / 12.92
    } else {
        ((s + 0.055) / 1.055).powf(2.4)
    }
}

/// An sRGB byte to linear [0, 1].
pub fn srgb8_to_linear(b: u8) -> f32 {
    srgb_to_linear(f32::from(b) / 255.0)
}

/// A source of field values, evaluated on the CPU (reference) or recorded on the GPU.
pub trait Field: Send + Sync {
    /// Short name for logs and debug labels.
    fn name(&self) -> &str;

    /// How [`FieldSample::rgb`] is encoded (the default: linear RGB).
    fn colour_space(&self) -> ColourSpace {
        ColourSpace::Linear
    }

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
