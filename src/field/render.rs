//! A CPU renderer for any [`Field`]: sphere tracing of the holistic SDF with [`Field::eval_points_cpu`] in
//! batches, one ray per pixel through the pixel centre, through an orthographic camera ([`OrthoCamera`]) or
//! a pinhole camera ([`PinholeCamera`], e.g. one of the model's six input cameras).
//!
//! Output per pixel: RGBA8 colour (sRGB-encoded, from the field's colour in its [`super::ColourSpace`], alpha 255 on the character
//! and 0 on the background), the semantic class (argmax of the probabilities, [`BACKGROUND`] where the ray
//! misses), the depth (the ray parameter of the hit: distance from the camera plane for an orthographic camera,
//! from the camera centre for a pinhole one) and the camera, whose [`Camera::model_point`] is the pixel ->
//! model-frame transform. It is written as the CPU reference of
//! a GPU six-view renderer: every ray is independent, marched in lock-step batches with a fixed step
//! budget, so a kernel can reproduce it step by step.
//!
//! The model frame is z up, the character faces +x (DESIGN.md); the front camera looks along -x with
//! image right = +y (the character's left) and image down = -z. Orbit cameras turn that about z by an
//! azimuth (0 is the front, 90 looks at the character's left side), like the six input views.
//!
//! The input cameras' world frame (`nn::cameras::INPUT_CAMERAS`, OpenGL camera-to-world: camera x
//! is image right, camera y image up, the camera looks along its -z) is the model frame itself, unscaled:
//! view 0 sits at +x (4.48 units out) with camera x = model +y and camera y = model +z, so its image is
//! the front camera's, in perspective (`tests/field_render_pinhole.rs` checks it on the reference
//! character).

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

/// How far past the world origin the rays of an input view reach (the character lies within 1 unit of it).
pub const INPUT_REACH: f32 = 1.6;

/// A pinhole camera: pixel `(x, y)` (column, row from the top; pixel centres at `i + 0.5`) is the ray from
/// `position` along the unit vector through `forward + ((x - cx) / fx) * right + ((y - cy) / fy) * down`;
/// depth is the distance along that ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    /// Camera centre, model frame.
    pub position: [f32; 3],
    /// Unit vector of image right.
    pub right: [f32; 3],
    /// Unit vector of image down.
    pub down: [f32; 3],
    /// Unit view direction (the optical axis).
    pub forward: [f32; 3],
    /// Focal lengths in pixels (x, y).
    pub focal: [f32; 2],
    /// Principal point in pixels (x, y).
    pub principal: [f32; 2],
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Largest ray distance before a ray counts as a miss.
    pub max_depth: f32,
}

fn normalised(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl PinholeCamera {
    /// The camera of one row of `nn::cameras::INPUT_CAMERAS` (OpenGL camera-to-world 3x4, row-major,
    /// then fx, fy, cx, cy normalised by the image size) for a `width` x `height` image. The axes are
    /// renormalised (the float16 rows are unit to 1e-4); rays travel up to `reach` past the distance of the
    /// world origin.
    pub fn from_input_camera(row: &[f32; 16], width: u32, height: u32, reach: f32) -> Result<Self> {
        if width == 0 || height == 0 || width > 8192 || height > 8192 {
            return Err(Error::invalid(format!(
                "render size {width}x{height}: each side must be 1..=8192 pixels"
            )));
        }
        if let Some(v) = row.iter().find(|v| !v.is_finite()) {
            return Err(Error::invalid(format!(
                "pinhole camera: value {v} is not finite"
            )));
        }
        if !(row[12] > 0.0 && row[13] > 0.0) {
            return Err(Error::invalid(format!(
                "pinhole camera: focal lengths fx {} fy {} must be > 0",
                row[12], row[13]
            )));
        }
        if !(reach.is_finite() && reach > 0.0) {
            return Err(Error::invalid(format!(
                "pinhole camera: reach {reach} must be finite and > 0"
            )));
        }
        let col = |k: usize| [row[k], row[4 + k], row[8 + k]];
        let (x, y, z) = (col(0), col(1), col(2));
        for (name, v) in [("x", x), ("y", y), ("z", z)] {
            let n = dot3(v, v).sqrt();
            if !(0.5..=2.0).contains(&n) {
                return Err(Error::invalid(format!(
                    "pinhole camera: axis {name} has length {n}; the 3x4 must hold a rotation"
                )));
            }
        }
        let position = [row[3], row[7], row[11]];
        let (w, h) = (width as f32, height as f32);
        Ok(PinholeCamera {
            position,
            right: normalised(x),
            down: normalised(y.map(|v| -v)),
            forward: normalised(z.map(|v| -v)),
            focal: [row[12] * w, row[13] * h],
            principal: [row[14] * w, row[15] * h],
            width,
            height,
            max_depth: dot3(position, position).sqrt() + reach,
        })
    }

    /// The unit ray direction through image position `(x, y)` (pixels).
    pub fn ray_dir(&self, x: f32, y: f32) -> [f32; 3] {
        let a = (x - self.principal[0]) / self.focal[0];
        let b = (y - self.principal[1]) / self.focal[1];
        let mut d = [0.0f32; 3];
        for (k, dk) in d.iter_mut().enumerate() {
            *dk = self.forward[k] + a * self.right[k] + b * self.down[k];
        }
        normalised(d)
    }

    /// The model point of image position `(x, y)` at ray distance `t`.
    pub fn model_point(&self, x: f32, y: f32, t: f32) -> [f32; 3] {
        let d = self.ray_dir(x, y);
        [0, 1, 2].map(|k| self.position[k] + t * d[k])
    }

    /// The image position (pixels) of a model point and its ray distance; points at or behind the camera
    /// plane get non-finite positions.
    pub fn project(&self, p: [f32; 3]) -> ([f32; 2], f32) {
        let d = [0, 1, 2].map(|k| p[k] - self.position[k]);
        let z = dot3(d, self.forward);
        let pos = if z > 0.0 {
            [
                self.principal[0] + self.focal[0] * dot3(d, self.right) / z,
                self.principal[1] + self.focal[1] * dot3(d, self.down) / z,
            ]
        } else {
            [f32::NAN; 2]
        };
        (pos, dot3(d, d).sqrt())
    }
}

/// Either camera; the renderer works through this.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Camera {
    /// Parallel rays.
    Ortho(OrthoCamera),
    /// Rays from one centre.
    Pinhole(PinholeCamera),
}

impl From<&OrthoCamera> for Camera {
    fn from(c: &OrthoCamera) -> Self {
        Camera::Ortho(*c)
    }
}

impl From<&PinholeCamera> for Camera {
    fn from(c: &PinholeCamera) -> Self {
        Camera::Pinhole(*c)
    }
}

impl From<&Camera> for Camera {
    fn from(c: &Camera) -> Self {
        *c
    }
}

impl Camera {
    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        match self {
            Camera::Ortho(c) => c.width,
            Camera::Pinhole(c) => c.width,
        }
    }

    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        match self {
            Camera::Ortho(c) => c.height,
            Camera::Pinhole(c) => c.height,
        }
    }

    /// Largest ray parameter before a miss.
    pub fn max_depth(&self) -> f32 {
        match self {
            Camera::Ortho(c) => c.max_depth,
            Camera::Pinhole(c) => c.max_depth,
        }
    }

    /// The model point of image position `(x, y)` (pixels) at ray parameter `t`.
    pub fn model_point(&self, x: f32, y: f32, t: f32) -> [f32; 3] {
        match self {
            Camera::Ortho(c) => c.model_point(x, y, t),
            Camera::Pinhole(c) => c.model_point(x, y, t),
        }
    }

    /// The image position (pixels) of a model point and its ray parameter.
    pub fn project(&self, p: [f32; 3]) -> ([f32; 2], f32) {
        match self {
            Camera::Ortho(c) => c.project(p),
            Camera::Pinhole(c) => c.project(p),
        }
    }

    /// The unit direction from model point `p` towards the camera.
    pub fn towards_camera(&self, p: [f32; 3]) -> [f32; 3] {
        match self {
            Camera::Ortho(c) => c.forward.map(|v| -v),
            Camera::Pinhole(c) => normalised([0, 1, 2].map(|k| c.position[k] - p[k])),
        }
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
    pub camera: Camera,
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
        self.camera.width()
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.camera.height()
    }

    /// The model-frame hit point of pixel `(i, j)`, `None` on a miss.
    pub fn hit_point(&self, i: u32, j: u32) -> Option<[f32; 3]> {
        if i >= self.width() {
            return None;
        }
        let t = *self.depth.get((j * self.width() + i) as usize)?;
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
pub fn render(field: &dyn Field, camera: impl Into<Camera>, opts: &TraceOptions) -> Result<Render> {
    let camera: Camera = camera.into();
    if !(opts.hit_epsilon.is_finite() && opts.hit_epsilon > 0.0) || opts.batch == 0 {
        return Err(Error::invalid(format!(
            "trace options: hit epsilon {} must be > 0 and batch {} >= 1",
            opts.hit_epsilon, opts.batch
        )));
    }
    let space = field.colour_space();
    let w = camera.width() as usize;
    let n = w * camera.height() as usize;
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
                if t[r] <= camera.max_depth() {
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
        camera,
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

impl PinholeCamera {
    /// The `view_render` kernel's parameters for this camera (all pixels, `opts`' epsilon and step budget).
    pub fn view_params(
        &self,
        opts: &TraceOptions,
    ) -> crate::kernels::view_render::ViewRenderParams {
        let [pos_x, pos_y, pos_z] = self.position;
        let [right_x, right_y, right_z] = self.right;
        let [down_x, down_y, down_z] = self.down;
        let [fwd_x, fwd_y, fwd_z] = self.forward;
        crate::kernels::view_render::ViewRenderParams {
            pos_x,
            pos_y,
            pos_z,
            right_x,
            right_y,
            right_z,
            down_x,
            down_y,
            down_z,
            fwd_x,
            fwd_y,
            fwd_z,
            fx: self.focal[0],
            fy: self.focal[1],
            cx: self.principal[0],
            cy: self.principal[1],
            width: self.width,
            count: self.width * self.height,
            base: 0,
            max_steps: opts.max_steps,
            hit_eps: opts.hit_epsilon,
            max_depth: self.max_depth,
            _p0: 0,
            _p1: 0,
        }
    }
}

impl PinholeCamera {
    /// The `view_depth` kernel's parameters for this camera (triangles `base..base + count`; triangles with a
    /// corner nearer than `near` along the view direction are skipped).
    pub fn depth_params(
        &self,
        base: u32,
        count: u32,
        near: f32,
    ) -> crate::kernels::view_depth::ViewDepthParams {
        let v = self.view_params(&TraceOptions::default());
        crate::kernels::view_depth::ViewDepthParams {
            pos_x: v.pos_x,
            pos_y: v.pos_y,
            pos_z: v.pos_z,
            right_x: v.right_x,
            right_y: v.right_y,
            right_z: v.right_z,
            down_x: v.down_x,
            down_y: v.down_y,
            down_z: v.down_z,
            fwd_x: v.fwd_x,
            fwd_y: v.fwd_y,
            fwd_z: v.fwd_z,
            fx: v.fx,
            fy: v.fy,
            cx: v.cx,
            cy: v.cy,
            width: self.width,
            height: self.height,
            base,
            count,
            near,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        }
    }
}

/// Renders the analytic reference character ([`super::ReferenceCharacter::new`]) through `camera` on the
/// GPU (`view_render`), in one submission per up to 2^20 pixels. Unlike [`render`], missed pixels are white
/// (alpha 0), the way the model's input views show the background; class and depth follow [`render`].
pub fn render_reference_gpu(
    gpu: &crate::gpu::Gpu,
    camera: &PinholeCamera,
    opts: &TraceOptions,
) -> Result<Render> {
    use crate::kernels::cpu::view_render::Pixel;
    use crate::kernels::view_render;
    if !(opts.hit_epsilon.is_finite() && opts.hit_epsilon > 0.0) {
        return Err(Error::invalid(format!(
            "trace options: hit epsilon {} must be > 0",
            opts.hit_epsilon
        )));
    }
    let n = camera.width * camera.height;
    let buf = gpu.buffer(
        "view_render pixels",
        u64::from(n) * view_render::PIXEL_BYTES,
    )?;
    let mut params = camera.view_params(opts);
    let chunk = 1u32 << 20;
    let mut base = 0u32;
    while base < n {
        params.base = base;
        params.count = chunk.min(n - base);
        let mut rec = gpu.record("view_render");
        view_render::record(&mut rec, &params, camera.height, &buf)?;
        rec.submit()?;
        base += params.count;
    }
    let words: Vec<[u32; 4]> = buf.read(0, n as usize)?;
    let mut rgba = Vec::with_capacity(n as usize * 4);
    let mut classes = Vec::with_capacity(n as usize);
    let mut depth = Vec::with_capacity(n as usize);
    for w in words {
        let p = Pixel::from_words(w);
        rgba.extend(p.bytes());
        classes.push(p.class.min(u32::from(BACKGROUND)) as u8);
        depth.push(p.depth);
    }
    Ok(Render {
        camera: Camera::Pinhole(*camera),
        rgba,
        classes,
        depth,
    })
}
