//! A CPU orthographic renderer for any [`Field`]: sphere tracing of the holistic SDF with
//! [`Field::eval_points_cpu`] in batches, one ray per pixel through the pixel centre.
//!
//! Output per pixel: RGBA8 colour (sRGB-encoded, from the field's colour in its [`super::ColourSpace`], alpha 255 on the character
//! and 0 on the background), the semantic class (argmax of the probabilities, [`BACKGROUND`] where the ray
//! misses), the depth (distance along the view direction from the camera plane) and the camera, whose
//! [`OrthoCamera::model_point`] is the pixel -> model-frame transform. It is written as the CPU reference of
//! a GPU six-view renderer: every ray is independent, marched in lock-step batches with a fixed step
//! budget, so a kernel can reproduce it step by step.
//!
//! The model frame is z up, the character faces +x (DESIGN.md); the front camera looks along -x with
//! image right = +y (the character's left) and image down = -z. Orbit cameras turn that about z by an
//! azimuth (0 is the front, 90 looks at the character's left side), like the six input views.

use super::{Field, FieldSample};
use crate::{Error, Result};

/// The class value of a pixel whose ray misses the character.
pub const BACKGROUND: u8 = 255;

/// An orthographic camera: pixel `(i, j)` (column, row; row 0 at the top) at depth `t` is the model point
/// `origin + ((i + 0.5) * right + (j + 0.5) * down) * pixel_size + t * forward`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrthoCamera {
    /// Model-frame position of the top-left corner of the image on the camera plane (where rays start).
    pub origin: [f32; 3],
    /// Unit vector of image right.
    pub right: [f32; 3],
    /// Unit vector of image down.
    pub down: [f32; 3],
    /// Unit view direction (rays travel along it).
    pub forward: [f32; 3],
    /// Side of a pixel, model units.
    pub pixel_size: f32,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Largest depth a ray travels before it counts as a miss.
    pub max_depth: f32,
}

impl OrthoCamera {
    /// A camera at `azimuth_deg` about the z axis (0: the front, looking along -x) whose image centre is the
    /// model point `centre` (its component along the view direction is ignored: rays start `reach` before
    /// the z axis and travel `2 * reach`), `pixel_size` units per pixel.
    pub fn orbit(
        azimuth_deg: f32,
        centre: [f32; 3],
        pixel_size: f32,
        width: u32,
        height: u32,
        reach: f32,
    ) -> Result<Self> {
        if width == 0 || height == 0 || width > 8192 || height > 8192 {
            return Err(Error::invalid(format!(
                "render size {width}x{height}: each side must be 1..=8192 pixels"
            )));
        }
        if !(pixel_size.is_finite() && pixel_size > 0.0) {
            return Err(Error::invalid(format!(
                "render pixel size {pixel_size}: must be finite and > 0"
            )));
        }
        if !(reach.is_finite() && reach > 0.0 && azimuth_deg.is_finite()) {
            return Err(Error::invalid(format!(
                "render camera: azimuth {azimuth_deg} and reach {reach} must be finite, reach > 0"
            )));
        }
        let a = azimuth_deg.to_radians();
        let (s, c) = a.sin_cos();
        // The camera sits on the +x side for azimuth 0 and looks back at the character.
        let forward = [-c, -s, 0.0];
        let right = [-s, c, 0.0];
        let down = [0.0, 0.0, -1.0];
        let half_w = 0.5 * width as f32 * pixel_size;
        let half_h = 0.5 * height as f32 * pixel_size;
        // Project the centre onto the plane through the z axis, then back off by `reach`.
        let along = centre[0] * forward[0] + centre[1] * forward[1];
        let mut origin = [0.0f32; 3];
        for k in 0..3 {
            origin[k] = centre[k]
                - along * forward[k]
                - reach * forward[k]
                - half_w * right[k]
                - half_h * down[k];
        }
        Ok(OrthoCamera {
            origin,
            right,
            down,
            forward,
            pixel_size,
            width,
            height,
            max_depth: 2.0 * reach,
        })
    }

    /// The front camera (azimuth 0) centred on `centre`.
    pub fn front(centre: [f32; 3], pixel_size: f32, width: u32, height: u32) -> Result<Self> {
        Self::orbit(0.0, centre, pixel_size, width, height, 0.8)
    }

    /// The model point of image position `(x, y)` (pixels; pixel centres at `i + 0.5`) at depth `t`.
    pub fn model_point(&self, x: f32, y: f32, t: f32) -> [f32; 3] {
        let mut p = [0.0f32; 3];
        for (k, pk) in p.iter_mut().enumerate() {
            *pk = self.origin[k]
                + (x * self.right[k] + y * self.down[k]) * self.pixel_size
                + t * self.forward[k];
        }
        p
    }

    /// The image position (pixels) of a model point, and its depth.
    pub fn project(&self, p: [f32; 3]) -> ([f32; 2], f32) {
        let d = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        let dot = |v: [f32; 3]| d[0] * v[0] + d[1] * v[1] + d[2] * v[2];
        (
            [
                dot(self.right) / self.pixel_size,
                dot(self.down) / self.pixel_size,
            ],
            dot(self.forward),
        )
    }

    /// The pixel -> model transform as a row-major 3x4 matrix acting on `(x, y, t, 1)`.
    pub fn pixel_to_model(&self) -> [[f32; 4]; 3] {
        let mut m = [[0.0f32; 4]; 3];
        for (k, row) in m.iter_mut().enumerate() {
            *row = [
                self.right[k] * self.pixel_size,
                self.down[k] * self.pixel_size,
                self.forward[k],
                self.origin[k],
            ];
        }
        m
    }
}

/// Sphere-tracing settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceOptions {
    /// A ray hits where the SDF falls below this (model units).
    pub hit_epsilon: f32,
    /// Step budget per ray; rays still marching after it count as misses.
    pub max_steps: u32,
    /// Points per [`Field::eval_points_cpu`] call.
    pub batch: usize,
}

impl Default for TraceOptions {
    fn default() -> Self {
        TraceOptions {
            hit_epsilon: 1e-4,
            max_steps: 256,
            batch: 1 << 16,
        }
    }
}

/// A rendered image of a field; see the module docs.
#[derive(Debug, Clone)]
pub struct Render {
    /// The camera (the pixel -> model transform).
    pub camera: OrthoCamera,
    /// RGBA8, row-major, row 0 at the top; sRGB colour, straight alpha.
    pub rgba: Vec<u8>,
    /// Semantic class per pixel (0 hair, 1 face skin, 2 body skin, 3 cloth), [`BACKGROUND`] on misses.
    pub classes: Vec<u8>,
    /// Depth of the hit along the view direction, `f32::INFINITY` on misses.
    pub depth: Vec<f32>,
}

impl Render {
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.camera.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.camera.height
    }

    /// The model-frame hit point of pixel `(i, j)`, `None` on a miss.
    pub fn hit_point(&self, i: u32, j: u32) -> Option<[f32; 3]> {
        let t = *self.depth.get((j * self.camera.width + i) as usize)?;
        t.is_finite()
            .then(|| self.camera.model_point(i as f32 + 0.5, j as f32 + 0.5, t))
    }
}

pub use super::{linear_to_srgb8, srgb8_to_linear};

/// The class of a sample: the most probable one (the lowest index on ties).
pub fn sample_class(s: &FieldSample) -> u8 {
    let mut best = 0usize;
    for c in 1..s.semantics.len() {
        if s.semantics[c] > s.semantics[best] {
            best = c;
        }
    }
    best as u8
}

/// Renders `field` through `camera`: sphere tracing in lock-step batches, then one evaluation at each hit
/// point for colour and class.
pub fn render(field: &dyn Field, camera: &OrthoCamera, opts: &TraceOptions) -> Result<Render> {
    if !(opts.hit_epsilon.is_finite() && opts.hit_epsilon > 0.0) || opts.batch == 0 {
        return Err(Error::invalid(format!(
            "trace options: hit epsilon {} must be > 0 and batch {} >= 1",
            opts.hit_epsilon, opts.batch
        )));
    }
    let space = field.colour_space();
    let w = camera.width as usize;
    let n = w * camera.height as usize;
    let mut t = vec![0.0f32; n];
    let mut depth = vec![f32::INFINITY; n];
    // Rays still marching.
    let mut active: Vec<u32> = (0..n as u32).collect();
    let mut points = Vec::with_capacity(opts.batch.min(n));
    let mut samples = vec![FieldSample::default(); opts.batch.min(n)];
    for _ in 0..opts.max_steps {
        if active.is_empty() {
            break;
        }
        let mut next = Vec::with_capacity(active.len());
        for chunk in active.chunks(opts.batch) {
            points.clear();
            for &r in chunk {
                let (i, j) = (r as usize % w, r as usize / w);
                points.push(camera.model_point(i as f32 + 0.5, j as f32 + 0.5, t[r as usize]));
            }
            field.eval_points_cpu(&points, &mut samples[..chunk.len()]);
            for (&r, s) in chunk.iter().zip(&samples) {
                let r = r as usize;
                if !s.sdf.is_finite() {
                    continue;
                }
                if s.sdf < opts.hit_epsilon {
                    depth[r] = t[r];
                    continue;
                }
                t[r] += s.sdf;
                if t[r] <= camera.max_depth {
                    next.push(r as u32);
                }
            }
        }
        active = next;
    }
    // Shade a hair's breadth inside the surface, where the winning part is the one the surface belongs to.
    let hits: Vec<usize> = (0..n).filter(|&r| depth[r].is_finite()).collect();
    let mut rgba = vec![0u8; n * 4];
    let mut classes = vec![BACKGROUND; n];
    for chunk in hits.chunks(opts.batch) {
        points.clear();
        for &r in chunk {
            let (i, j) = (r % w, r / w);
            points.push(camera.model_point(
                i as f32 + 0.5,
                j as f32 + 0.5,
                depth[r] + opts.hit_epsilon,
            ));
        }
        field.eval_points_cpu(&points, &mut samples[..chunk.len()]);
        for (&r, s) in chunk.iter().zip(&samples) {
            for k in 0..3 {
                rgba[4 * r + k] = space.to_srgb8(s.rgb[k]);
            }
            rgba[4 * r + 3] = 255;
            classes[r] = sample_class(s);
            depth[r] += opts.hit_epsilon;
        }
    }
    Ok(Render {
        camera: *camera,
        rgba,
        classes,
        depth,
    })
}

/// The front camera of the reference character's head ([`super::ReferenceCharacter`]): a square crop
/// 0.36 units wide centred at (y 0, z 0.64), from the chin to above the brows, `size` pixels a side.
pub fn reference_face_camera(size: u32) -> Result<OrthoCamera> {
    if size == 0 || size > 8192 {
        return Err(Error::invalid(format!(
            "face render size {size}: must be 1..=8192 pixels"
        )));
    }
    OrthoCamera::front([0.0, 0.0, 0.64], 0.36 / size as f32, size, size)
}
