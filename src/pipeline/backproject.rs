//! Input-view back-projection for the texture bake: where one of the six input views sees a texel's
//! surface point, its (sharper) colour replaces the field's.
//!
//! 1. Visibility: every layer's mesh (all of them: hair occludes the face, cloth the body) is rasterised
//!    into a depth buffer per view on the GPU (`view_depth`, [`depth_buffers`]), which keeps per pixel the
//!    nearest depth and which layer's mesh it belongs to.
//! 2. Gather (CPU, per texel, [`Views::colour`]; only texels whose field class at the point is one their
//!    layer keeps, see `bake::bake_layer_with_views`): for each view, the texel's projected surface point `p`
//!    (model frame) is visible when it projects at least one pixel inside the image, the 3 x 3 pixels around
//!    it are all covered by the meshes (an erosion of the view's coverage by one pixel, so a silhouette
//!    never mixes in the white background), the nearest surface at its pixel is its own layer's or one
//!    sharing classes with it (the holistic layer's surface is the parts'; a body point under the cloth is
//!    hidden however thin the cloth), and its ray distance is at most the depth
//!    buffer's there plus [`BackProjectOptions::depth_tolerance_voxels`] fine voxels (the layer's own
//!    parts in front: an arm before the torso). A visible view has weight
//!    `max(0, cos(n, towards camera))^k` (`n` the mesh's interpolated normal; views under
//!    [`BackProjectOptions::min_cos`] are dropped: grazing pixels smear); its colour is the bilinear sample
//!    of the view (sRGB values in [0, 1]) and is kept only when its Euclidean distance to the field's colour
//!    (sRGB, [0, 1] per channel) is at most [`BackProjectOptions::agreement`]. Kept views are blended by
//!    weight (in sRGB); a texel with none keeps the field's colour.

use crate::field::render::{PinholeCamera, Render, INPUT_REACH};
use crate::gpu::Gpu;
use crate::kernels::cpu::view_depth::unpack;
use crate::kernels::view_depth::{self, EMPTY};
use crate::mesh::Mesh;
use crate::nn::cameras::{INPUT_CAMERAS, N_VIEWS};
use crate::{Error, Result};

/// Triangles with a corner nearer to a camera than this (model units along its axis) are not drawn.
pub const NEAR: f32 = 1e-3;
/// Triangles per `view_depth` dispatch.
const TRIANGLES_PER_DISPATCH: u32 = 1 << 18;

/// The thresholds of the gather.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackProjectOptions {
    /// A point is visible when its ray distance exceeds the depth buffer's by at most this many fine voxels
    /// (the simplified mesh lies within the bake's projection bound of the surface).
    pub depth_tolerance_voxels: f32,
    /// Exponent `k` of the cosine weight.
    pub cos_power: f32,
    /// Views whose cosine is below this are not used.
    pub min_cos: f32,
    /// Largest sRGB distance (Euclidean, [0, 1] per channel) between a view's and the field's colour.
    pub agreement: f32,
}

impl Default for BackProjectOptions {
    fn default() -> Self {
        BackProjectOptions {
            depth_tolerance_voxels: 3.0,
            cos_power: 4.0,
            min_cos: 0.2,
            agreement: 0.35,
        }
    }
}

/// The input views and what they see.
#[derive(Debug, Clone)]
pub struct Views {
    /// One camera per view (its image size is the view's).
    pub cameras: Vec<PinholeCamera>,
    /// Per view, `width * height` sRGB colours in [0, 1], row-major, row 0 at the top.
    pub rgb: Vec<Vec<[f32; 3]>>,
    /// Per view, the depth buffer of the meshes (see [`depth_buffers`]); empty until [`Views::set_depth`].
    pub depth: Vec<Vec<u32>>,
    /// The gather's thresholds.
    pub opts: BackProjectOptions,
}

impl Views {
    /// The six prepared input views of `generate_from_views` (`[6, 3, S, S]`, planar, values in [0, 1])
    /// with the model's input cameras.
    pub fn from_prepared(views: &[f32]) -> Result<Views> {
        let per = views.len() / (N_VIEWS * 3);
        let s = (per as f64).sqrt() as usize;
        if s == 0 || s * s * 3 * N_VIEWS != views.len() {
            return Err(Error::invalid(format!(
                "back-projection: {} view values are not six square RGB images",
                views.len()
            )));
        }
        let mut cameras = Vec::with_capacity(N_VIEWS);
        let mut rgb = Vec::with_capacity(N_VIEWS);
        for (v, row) in INPUT_CAMERAS.iter().enumerate() {
            cameras.push(PinholeCamera::from_input_camera(
                row,
                s as u32,
                s as u32,
                INPUT_REACH,
            )?);
            let plane = |c: usize| &views[(v * 3 + c) * s * s..(v * 3 + c + 1) * s * s];
            let (r, g, b) = (plane(0), plane(1), plane(2));
            rgb.push((0..s * s).map(|k| [r[k], g[k], b[k]]).collect());
        }
        Ok(Views {
            cameras,
            rgb,
            depth: Vec::new(),
            opts: BackProjectOptions::default(),
        })
    }

    /// Views from renders through pinhole cameras (e.g. `field::render::render_reference_gpu` of the six
    /// input cameras): their RGBA8 colour (alpha ignored: the meshes' depth decides coverage).
    pub fn from_renders(renders: &[Render]) -> Result<Views> {
        let mut cameras = Vec::with_capacity(renders.len());
        let mut rgb = Vec::with_capacity(renders.len());
        for (v, r) in renders.iter().enumerate() {
            let crate::field::render::Camera::Pinhole(c) = r.camera else {
                return Err(Error::invalid(format!(
                    "back-projection: view {v} is not a pinhole render"
                )));
            };
            cameras.push(c);
            rgb.push(
                r.rgba
                    .chunks_exact(4)
                    .map(|p| [0, 1, 2].map(|k| f32::from(p[k]) / 255.0))
                    .collect(),
            );
        }
        Ok(Views {
            cameras,
            rgb,
            depth: Vec::new(),
            opts: BackProjectOptions::default(),
        })
    }

    /// Rasterises `meshes` (output frame; mesh `k` has tag `k`) into every view's depth buffer on the GPU.
    pub fn set_depth(&mut self, gpu: &Gpu, meshes: &[&Mesh]) -> Result<()> {
        self.depth = depth_buffers(gpu, &self.cameras, meshes)?;
        Ok(())
    }

    /// The blended colour of the views that see model point `p` with unit normal `n` on a mesh whose
    /// nearest surface may be any with a tag in the bit mask `accept` (bit k: mesh k) and agree with the field's colour `field` (sRGB in [0, 1]); `None` where none does. `voxel` is
    /// the fine voxel edge.
    pub fn colour(
        &self,
        p: [f32; 3],
        n: [f32; 3],
        accept: u8,
        field: [f32; 3],
        voxel: f32,
    ) -> Option<[f32; 3]> {
        let o = &self.opts;
        let tol = o.depth_tolerance_voxels * voxel;
        let (mut acc, mut wsum) = ([0f32; 3], 0f32);
        for (v, cam) in self.cameras.iter().enumerate() {
            let Some(depth) = self.depth.get(v) else {
                continue;
            };
            let to = crate::field::render::Camera::Pinhole(*cam).towards_camera(p);
            let cos = n[0] * to[0] + n[1] * to[1] + n[2] * to[2];
            if cos.is_nan() || cos < o.min_cos {
                continue;
            }
            let ([x, y], t) = cam.project(p);
            let (w, h) = (cam.width as f32, cam.height as f32);
            if !(x >= 1.0 && y >= 1.0 && x <= w - 1.0 && y <= h - 1.0) {
                continue;
            }
            let (i, j) = (x as usize, y as usize);
            let wi = cam.width as usize;
            let covered =
                (j - 1..=j + 1).all(|jj| (i - 1..=i + 1).all(|ii| depth[jj * wi + ii] < EMPTY));
            let (front, front_tag) = unpack(depth[j * wi + i]);
            if !covered || (accept >> front_tag) & 1 == 0 || t > front + tol {
                continue;
            }
            let c = bilinear(&self.rgb[v], cam.width, cam.height, x, y);
            let d = (0..3)
                .map(|k| (c[k] - field[k]).powi(2))
                .sum::<f32>()
                .sqrt();
            if d > o.agreement {
                continue;
            }
            let wt = cos.powf(o.cos_power);
            for k in 0..3 {
                acc[k] += wt * c[k];
            }
            wsum += wt;
        }
        (wsum > 0.0).then(|| acc.map(|a| a / wsum))
    }
}

/// Bilinear sample at image position `(x, y)` (pixels; centres at `i + 0.5`, clamped to the edge).
fn bilinear(img: &[[f32; 3]], w: u32, h: u32, x: f32, y: f32) -> [f32; 3] {
    let (fx, fy) = (x - 0.5, y - 0.5);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (ax, ay) = (fx - x0, fy - y0);
    let mut out = [0f32; 3];
    for (dy, wy) in [(0i64, 1.0 - ay), (1, ay)] {
        for (dx, wx) in [(0i64, 1.0 - ax), (1, ax)] {
            let xi = (x0 as i64 + dx).clamp(0, i64::from(w) - 1) as usize;
            let yi = (y0 as i64 + dy).clamp(0, i64::from(h) - 1) as usize;
            let c = img[yi * w as usize + xi];
            for k in 0..3 {
                out[k] += wx * wy * c[k];
            }
        }
    }
    out
}

/// Most meshes [`depth_buffers`] tells apart (the tag has 3 bits).
pub const MAX_MESHES: usize = 8;

/// The depth buffer of `meshes` (output frame; at most [`MAX_MESHES`]) in each of `cameras`, rasterised on
/// the GPU by `view_depth`: per pixel the nearest ray distance with its low 3 bits replaced by the index of
/// the mesh it belongs to ([`unpack`] splits them; [`EMPTY`] where no triangle covers the pixel).
pub fn depth_buffers(
    gpu: &Gpu,
    cameras: &[PinholeCamera],
    meshes: &[&Mesh],
) -> Result<Vec<Vec<u32>>> {
    if meshes.len() > MAX_MESHES {
        return Err(Error::invalid(format!(
            "back-projection: {} meshes; the depth buffer tells at most {MAX_MESHES} apart",
            meshes.len()
        )));
    }
    let mut verts: Vec<[f32; 4]> = Vec::new();
    let mut indices: Vec<u32> = Vec::new();
    for (tag, m) in meshes.iter().enumerate() {
        let base = u32::try_from(verts.len())
            .map_err(|_| Error::invalid("back-projection: too many vertices"))?;
        verts.extend(m.positions.iter().map(|&p| {
            // The output frame back to the model frame (bake::output_to_model, which imports this file).
            let q = [p[2], p[0], p[1]];
            [q[0], q[1], q[2], tag as f32]
        }));
        indices.extend(m.indices.iter().map(|&i| base + i));
    }
    let n_tri = (indices.len() / 3) as u32;
    let mut out = Vec::with_capacity(cameras.len());
    if n_tri == 0 {
        for c in cameras {
            out.push(vec![EMPTY; (c.width * c.height) as usize]);
        }
        return Ok(out);
    }
    let vb = gpu.buffer_from("view_depth verts", &verts)?;
    let ib = gpu.buffer_from("view_depth indices", &indices)?;
    for c in cameras {
        let pixels = u64::from(c.width) * u64::from(c.height);
        let db = gpu.buffer("view_depth depth", pixels * 4)?;
        let mut rec = gpu.record("view_depth");
        rec.fill(&db, EMPTY);
        let mut base = 0;
        while base < n_tri {
            let count = TRIANGLES_PER_DISPATCH.min(n_tri - base);
            view_depth::record(&mut rec, &c.depth_params(base, count, NEAR), &vb, &ib, &db)?;
            base += count;
        }
        rec.submit()?;
        out.push(db.read::<u32>(0, pixels as usize)?);
    }
    Ok(out)
}
