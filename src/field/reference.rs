//! The built-in analytic reference character as a [`Field`]: ground truth for the extraction, the
//! textures and the image path. Its shape, colours and semantics are the CPU reference of
//! `shaders/reference_character.wgsl` ([`crate::kernels::cpu::reference_character`]); this module adds the
//! layer solids, exact inside tests and surface sampling the tests use as truth, and binds the kernel to a
//! device.

use glam::Vec3;

use super::{DeviceField, Field, FieldSample, GridSpec, Layer, N_CUBE_WEIGHTS};
use crate::gpu::{Buffer, BufferSlice, Gpu, Recorder};
pub use crate::kernels::cpu::reference_character::{FacePart, PartDistances, ReferenceParams};
use crate::Result;

/// The analytic reference character; see the module docs.
#[derive(Debug, Clone, Default)]
pub struct ReferenceCharacter {
    /// Its parameters.
    pub params: ReferenceParams,
}

impl ReferenceCharacter {
    /// The character with [`ReferenceParams::default`].
    pub fn new() -> Self {
        Self::default()
    }

    /// The character with `params`.
    pub fn with_params(params: ReferenceParams) -> Self {
        ReferenceCharacter { params }
    }

    /// The three part SDFs at `p`.
    pub fn parts(&self, p: [f32; 3]) -> PartDistances {
        self.params.parts(p)
    }

    /// The field sample at `p`: holistic SDF, softmax semantics, the winning part's colour.
    pub fn eval_sample(&self, p: [f32; 3]) -> FieldSample {
        self.params.eval_sample(p)
    }

    /// The exact painted part at `p` (ground truth of the face layers): [`FacePart::None`] off the face
    /// skin; otherwise skin, eye white, iris, pupil, highlight, lash line, brow or mouth, the part whose
    /// colour [`Self::eval_sample`] gives `p`.
    pub fn face_part(&self, p: [f32; 3]) -> FacePart {
        self.params.face_part(p)
    }

    /// SDF of a layer's solid (a 1-Lipschitz bound, exact away from the boolean seams): body, cloth minus
    /// body, hair minus body and cloth, and the unions for [`Layer::Whole`] and [`Layer::NoHair`].
    pub fn layer_sdf(&self, layer: Layer, p: [f32; 3]) -> f32 {
        let d = self.parts(p);
        match layer {
            Layer::Whole => d.body.min(d.cloth).min(d.hair),
            Layer::NoHair => d.body.min(d.cloth),
            Layer::Body => d.body,
            Layer::Cloth => d.cloth.max(-d.body),
            Layer::Hair => d.hair.max(-d.body).max(-d.cloth),
        }
    }

    /// The exact inside test of a layer's solid, for ground truth (body > cloth > hair where they overlap).
    pub fn inside(&self, layer: Layer, p: [f32; 3]) -> bool {
        let d = self.parts(p);
        let body = d.body < 0.0;
        let cloth = d.cloth < 0.0 && !body;
        let hair = d.hair < 0.0 && !body && d.cloth >= 0.0;
        match layer {
            Layer::Whole => body || d.cloth < 0.0 || d.hair < 0.0,
            Layer::NoHair => body || cloth,
            Layer::Body => body,
            Layer::Cloth => cloth,
            Layer::Hair => hair,
        }
    }

    /// Points on the true surface of `layer`'s solid (the zero set of [`Self::layer_sdf`]), close to
    /// uniform by area: uniform samples of a thin band around the surface, each projected onto it by
    /// Newton steps along a finite-difference gradient; only points that reach `|d| < 1e-6` are kept.
    /// Deterministic for a given `seed`. Returns fewer than `n` points only if the layer is empty.
    pub fn sample_surface(&self, layer: Layer, n: usize, seed: u64) -> Vec<[f32; 3]> {
        const CELL: f32 = 0.02;
        const BAND: f32 = 0.004;
        let lo = Vec3::new(-0.7, -0.7, -1.05);
        let dims = [70usize, 70, 105];
        // Cells whose centre is within the half-diagonal plus the band can hold band points (1-Lipschitz);
        // sampling equal cells uniformly keeps the band sample uniform.
        let reach = CELL * 0.8661 + BAND;
        let mut cells = Vec::new();
        for ix in 0..dims[0] {
            for iy in 0..dims[1] {
                for iz in 0..dims[2] {
                    let c =
                        lo + Vec3::new(ix as f32 + 0.5, iy as f32 + 0.5, iz as f32 + 0.5) * CELL;
                    if self.layer_sdf(layer, c.to_array()).abs() < reach {
                        cells.push(c - Vec3::splat(0.5 * CELL));
                    }
                }
            }
        }
        let mut out = Vec::with_capacity(n);
        if cells.is_empty() {
            return out;
        }
        let mut rng = SplitMix64(seed);
        let mut tries: u64 = 0;
        // Guard against a layer whose band is empty though some cells passed the coarse test.
        let max_tries = 200 * n as u64 + 100_000;
        while out.len() < n && tries < max_tries {
            tries += 1;
            let cell = cells[(rng.next_u64() % cells.len() as u64) as usize];
            let p = cell + Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * CELL;
            if self.layer_sdf(layer, p.to_array()).abs() >= BAND {
                continue;
            }
            if let Some(s) = self.project(layer, p) {
                out.push(s.to_array());
            }
        }
        out
    }

    /// Newton projection of `p` onto the zero set of a layer SDF; `None` if it does not converge.
    fn project(&self, layer: Layer, mut p: Vec3) -> Option<Vec3> {
        const H: f32 = 1e-4;
        let start = p;
        for _ in 0..12 {
            let d = self.layer_sdf(layer, p.to_array());
            if d.abs() < 1e-6 {
                return Some(p);
            }
            let mut g = Vec3::ZERO;
            for a in 0..3 {
                let mut e = Vec3::ZERO;
                e[a] = H;
                g[a] = (self.layer_sdf(layer, (p + e).to_array())
                    - self.layer_sdf(layer, (p - e).to_array()))
                    / (2.0 * H);
            }
            let g2 = g.length_squared();
            if g2 < 0.25 {
                return None;
            }
            p -= g * (d / g2);
            // A projection that wanders off was caught by another sheet of the surface: drop it.
            if (p - start).length() > 0.02 {
                return None;
            }
        }
        let d = self.layer_sdf(layer, p.to_array());
        (d.abs() < 1e-6).then_some(p)
    }
}

/// splitmix64: a tiny, good-enough deterministic generator for ground-truth sampling.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 24 random bits.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }
}

impl Field for ReferenceCharacter {
    fn name(&self) -> &str {
        "reference_character"
    }

    fn eval_points_cpu(&self, points: &[[f32; 3]], out: &mut [FieldSample]) {
        for (p, o) in points.iter().zip(out.iter_mut()) {
            *o = self.eval_sample(*p);
        }
    }

    fn cube_weights_cpu(&self, _grid: &GridSpec, cubes: &[u32], out: &mut [[f32; N_CUBE_WEIGHTS]]) {
        // No learned weights: zeros normalise to the unit weights of plain dual marching cubes.
        for o in out.iter_mut().take(cubes.len()) {
            *o = [0.0; N_CUBE_WEIGHTS];
        }
    }

    /// The WGSL kernel hard-codes the default parameters, so only the default character runs on the GPU.
    fn device<'f>(&'f self, _gpu: &Gpu) -> Result<Box<dyn DeviceField + 'f>> {
        if self.params != ReferenceParams::default() {
            return Err(crate::Error::invalid(
                "the GPU reference character implements the default parameters only; use the CPU path for others",
            ));
        }
        Ok(Box::new(DeviceReference))
    }
}

/// The reference character bound to a device (no resources: its parameters are WGSL constants).
pub struct DeviceReference;

impl DeviceField for DeviceReference {
    fn record_points<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        points: BufferSlice<'a>,
        samples: BufferSlice<'a>,
        count: u32,
    ) -> Result<()> {
        crate::kernels::reference_character::record_points(rec, points, samples, count)
    }

    fn record_cube_weights<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        _grid: &GridSpec,
        _cubes: BufferSlice<'a>,
        weights: &'a Buffer,
        _count: u32,
    ) -> Result<()> {
        // No learned weights: zeros normalise to the unit weights of plain dual marching cubes.
        rec.fill(weights, 0);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holistic_sdf_is_the_whole_layer() {
        let c = ReferenceCharacter::new();
        let mut rng = SplitMix64(5);
        for _ in 0..20_000 {
            let p = [
                rng.next_f32() * 1.4 - 0.7,
                rng.next_f32() * 1.4 - 0.7,
                rng.next_f32() * 2.1 - 1.05,
            ];
            assert_eq!(c.eval_sample(p).sdf, c.layer_sdf(Layer::Whole, p));
        }
    }

    #[test]
    fn cube_weights_are_zero() {
        let c = ReferenceCharacter::new();
        let mut w = [[1.0f32; N_CUBE_WEIGHTS]; 3];
        c.cube_weights_cpu(&GridSpec::stdgen([4, 4, 6]), &[0, 1, 2], &mut w);
        assert_eq!(w, [[0.0; N_CUBE_WEIGHTS]; 3]);
    }
}
