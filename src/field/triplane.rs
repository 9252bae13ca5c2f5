//! The network's field: triplanes decoded by the S-LRM's MLP heads, as a [`Field`] the extraction can ask.
//!
//! The decoder itself belongs to the network (`nn::decoder` runs it on the GPU, `nn::reference` on the
//! CPU); this adapter only holds the planes and asks the decoder through [`TriplaneDecoder`], so the
//! extraction and the network never import each other.

use super::{ColourSpace, DeviceField, Field, FieldSample, GridSpec, N_CUBE_WEIGHTS};
use crate::gpu::{Budget, Gpu, Tensor};
use crate::{Error, Result};
use std::sync::Arc;

/// What the triplane field needs from the network's decoder.
pub trait TriplaneDecoder: Send + Sync {
    /// Channels per plane.
    fn channels(&self) -> usize;

    /// Resolution of the planes it decodes.
    fn res(&self) -> usize;

    /// Samples at `points` (model frame) from host planes `[3, C, R, R]`, on the CPU reference.
    fn eval_points_cpu(&self, planes: &[f32], points: &[[f32; 3]], out: &mut [FieldSample]);

    /// Raw FlexiCubes weights of `cubes` of `grid` from host planes, on the CPU reference (corner features
    /// at the undeformed lattice vertices; cubes outside `grid` get zeros).
    fn cube_weights_cpu(
        &self,
        planes: &[f32],
        grid: &GridSpec,
        cubes: &[u32],
        out: &mut [[f32; N_CUBE_WEIGHTS]],
    );

    /// Binds the decoder and `planes` (on `gpu`) for one extraction.
    fn bind<'f>(&'f self, gpu: &Gpu, planes: Arc<Tensor>) -> Result<Box<dyn DeviceField + 'f>>;
}

/// Triplanes plus the decoder that reads them. Keeps a host copy of the planes for the CPU methods and,
/// when the planes came from the GPU, the device copy the extraction binds.
pub struct TriplaneField {
    decoder: Arc<dyn TriplaneDecoder>,
    planes: Vec<f32>,
    device: Option<Arc<Tensor>>,
}

impl std::fmt::Debug for TriplaneField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TriplaneField(3 x {} x {}^2, on device: {})",
            self.decoder.channels(),
            self.decoder.res(),
            self.device.is_some()
        )
    }
}

impl TriplaneField {
    /// A field over host planes `[3, C, R, R]` (C and R as `decoder` reads them).
    pub fn new(decoder: Arc<dyn TriplaneDecoder>, planes: Vec<f32>) -> Result<Self> {
        let (c, r) = (decoder.channels(), decoder.res());
        let want = 3 * c * r * r;
        if planes.len() != want || r == 0 {
            return Err(Error::invalid(format!(
                "TriplaneField: planes hold {} values, expected 3 x {c} x {r} x {r} = {want}",
                planes.len()
            )));
        }
        Ok(TriplaneField {
            decoder,
            planes,
            device: None,
        })
    }

    /// A field over planes already on a device (`[3, C, R, R]`); a host copy is taken for the CPU methods.
    pub fn on_device(decoder: Arc<dyn TriplaneDecoder>, planes: Tensor) -> Result<Self> {
        let (c, r) = (decoder.channels(), decoder.res());
        if planes.shape != [3, c, r, r] {
            return Err(Error::invalid(format!(
                "triplane field: planes of shape {:?}, the decoder reads [3, {c}, {r}, {r}]",
                planes.shape
            )));
        }
        let host = planes.to_vec()?;
        let mut f = TriplaneField::new(decoder, host)?;
        f.device = Some(Arc::new(planes));
        Ok(f)
    }

    /// The planes `[3, C, R, R]` (host copy).
    pub fn planes(&self) -> &[f32] {
        &self.planes
    }

    /// The planes on the device, when the field was made from a device tensor.
    pub fn device_planes(&self) -> Option<&Tensor> {
        self.device.as_deref()
    }

    /// Channels per plane.
    pub fn channels(&self) -> usize {
        self.decoder.channels()
    }

    /// Plane resolution.
    pub fn res(&self) -> usize {
        self.decoder.res()
    }
}

impl Field for TriplaneField {
    fn name(&self) -> &str {
        "triplane"
    }

    /// The network's rgb head outputs sRGB values.
    fn colour_space(&self) -> ColourSpace {
        ColourSpace::Srgb
    }

    fn eval_points_cpu(&self, points: &[[f32; 3]], out: &mut [FieldSample]) {
        self.decoder.eval_points_cpu(&self.planes, points, out)
    }

    fn cube_weights_cpu(&self, grid: &GridSpec, cubes: &[u32], out: &mut [[f32; N_CUBE_WEIGHTS]]) {
        self.decoder
            .cube_weights_cpu(&self.planes, grid, cubes, out)
    }

    /// Binds the device planes, or uploads the host copy when the field has none on `gpu`.
    fn device<'f>(&'f self, gpu: &Gpu) -> Result<Box<dyn DeviceField + 'f>> {
        let planes = match &self.device {
            Some(t) if t.buf.is_on(gpu) => t.clone(),
            _ => {
                let (c, r) = (self.channels(), self.res());
                Arc::new(Tensor::from_slice(
                    gpu,
                    &Budget::new(u64::MAX),
                    "triplanes",
                    &[3, c, r, r],
                    &self.planes,
                )?)
            }
        };
        self.decoder.bind(gpu, planes)
    }
}
