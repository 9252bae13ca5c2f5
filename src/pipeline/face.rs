//! The face layers of a generated character: the body layer's face chart (see
//! [`crate::mesh::atlas::unwrap_with_face_chart`]) is the front camera's orthographic projection, so its
//! square of the baked base colour texture is a front view of the face. [`face_layers`] crops it (with
//! the bake's per-texel classes, and the depth and model-frame transform of every texel from the chart's
//! triangles) and runs [`crate::face::decompose`] on the crop; the result's layers are at the crop's
//! size, and its gaze contract's UV numbers are in the body layer's UV space.

use super::bake::{Image, LayerTextures};
use crate::face::{self, ExternalLayers, FaceInput, FaceOutcome};
use crate::mesh::atlas::FaceChart;
use crate::mesh::{model_to_output, Mesh};
use crate::{Error, Result};

/// The face of a generated character.
#[derive(Debug, Clone)]
pub struct FaceResult {
    /// The decomposition: layers at the crop's size (iris, brow/lash, eye mask, base skin) and the gaze
    /// contract (UV numbers in the body layer's UV space, 3D eye centres in the model frame), or why there
    /// are none.
    pub outcome: FaceOutcome,
    /// The crop: `[x0, y0, width, height]` in texels of the body layer's textures.
    pub crop: [u32; 4],
    /// Edge of the body layer's square textures, in texels.
    pub texture_size: u32,
    /// The eye centres in the output frame (glTF), one per eye found.
    pub eye_centres: Vec<[f32; 3]>,
    /// Per crop pixel: whether a face-chart triangle covers its centre.
    pub covered: Vec<bool>,
    /// The iris primitive (the face-chart triangles under the eye mask, lifted [`IRIS_LIFT`]), with the
    /// eyes found.
    pub iris: Option<FacePrimitive>,
    /// The brow/lash overlay primitive (the face-chart triangles under the brow/lash layer, lifted
    /// [`BROW_LASH_LIFT`]), with the eyes found.
    pub brow_lash: Option<FacePrimitive>,
    /// The eye-opening mask at the body's texture size (R8: 255 inside an opening, 0 elsewhere and
    /// outside the crop), with the eyes found; on the body's UVs like the iris and brow/lash textures.
    pub eye_mask: Option<MaskImage>,
    /// What the layers were computed from: the canonical front crop (RGBA8 sRGB; alpha 255 where a chart
    /// triangle covers the texel, else 0), its class map (one byte a texel, as [`FaceInput::classes`];
    /// 255 where uncovered), the crop-pixel -> model-frame transform and the depth of every texel.
    pub input: CropInput,
}

/// The inputs of a face decomposition (see [`FaceResult::input`]).
#[derive(Debug, Clone)]
pub struct CropInput {
    /// `4 * w * h` bytes, RGBA8 sRGB.
    pub rgba: Vec<u8>,
    /// `w * h` class bytes.
    pub classes: Vec<u8>,
    /// Row-major 3x4 matrix from `(x, y, depth, 1)` to the model frame.
    pub projection: [[f32; 4]; 3],
    /// `w * h` depths (NaN where uncovered).
    pub depth: Vec<f32>,
}

/// A one-byte-per-texel image (masks), rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MaskImage {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// `width * height` bytes.
    pub texels: Vec<u8>,
}

/// Lift of the iris patch along the vertex normals, model units (0.5 mm on a 1.9 m figure's scale).
pub const IRIS_LIFT: f32 = 0.0005;
/// Lift of the brow/lash overlay along the vertex normals, model units.
pub const BROW_LASH_LIFT: f32 = 0.00025;

/// An overlay primitive of the body: face-chart triangles lifted along their vertex normals, on the body's
/// UVs, with a texture of the body's size holding one face layer at the crop (transparent elsewhere), so
/// the gaze contract's UV offsets apply to it as they are.
#[derive(Debug, Clone)]
pub struct FacePrimitive {
    /// The patch (output frame); `weld` holds the body render vertex each vertex was copied from.
    pub mesh: Mesh,
    /// The layer's texture (RGBA8 sRGB, straight alpha).
    pub image: Image,
}

impl FaceResult {
    /// The body layer's UV of crop pixel coordinates `px` (pixel centres at `i + 0.5`).
    pub fn crop_to_uv(&self, px: [f32; 2]) -> [f32; 2] {
        let s = self.texture_size as f32;
        [
            (self.crop[0] as f32 + px[0]) / s,
            (self.crop[1] as f32 + px[1]) / s,
        ]
    }

    /// The crop-to-UV transform, row-major 2x3: `uv = M * (x, y, 1)` for continuous crop pixel
    /// coordinates (pixel `(i, j)` covers `[i, i + 1) x [j, j + 1)`, its centre is `(i + 0.5, j + 0.5)`),
    /// so a layer texel's centre maps to the body UV where the texture's texel centre is.
    pub fn crop_to_uv_affine(&self) -> [f32; 6] {
        let s = self.texture_size as f32;
        [
            1.0 / s,
            0.0,
            self.crop[0] as f32 / s,
            0.0,
            1.0 / s,
            self.crop[1] as f32 / s,
        ]
    }

    /// The face recomputed from an external model's three layers (see [`crate::face::external`]) over
    /// the same crop, mesh and chart: new layers, eye-opening masks, iris ellipses, gaze contract, eye
    /// centres and primitives. `self` is left as it was; on error nothing is computed.
    pub fn with_layers(
        &self,
        mesh: &Mesh,
        chart: &FaceChart,
        layers: &ExternalLayers<'_>,
    ) -> Result<FaceResult> {
        let input = FaceInput {
            width: self.crop[2],
            height: self.crop[3],
            rgba: &self.input.rgba,
            classes: Some(&self.input.classes),
            projection: Some((self.input.projection, &self.input.depth)),
        };
        let l = face::from_layers(&input, layers)?;
        Ok(finish(
            mesh,
            chart,
            FaceOutcome::Layers(Box::new(l)),
            self.crop,
            self.texture_size,
            self.covered.clone(),
            self.input.clone(),
        ))
    }

    /// The layers, if the eyes were found.
    pub fn layers(&self) -> Option<&face::FaceLayers> {
        match &self.outcome {
            FaceOutcome::Layers(l) => Some(l),
            FaceOutcome::Unavailable(..) => None,
        }
    }

    /// One line for people: the eyes and their gaze travel, or the reason there are none.
    pub fn describe(&self) -> String {
        match &self.outcome {
            FaceOutcome::Layers(l) => {
                let eyes: Vec<String> = l
                    .gaze
                    .eyes
                    .iter()
                    .map(|e| {
                        let t = e.travel_px;
                        format!(
                            "{} eye at uv ({:.3}, {:.3}), iris travel left {} right {} up {} down {} texels",
                            if e.image_right { "image-right" } else { "image-left" },
                            e.eye_centre_uv[0],
                            e.eye_centre_uv[1],
                            t.left,
                            t.right,
                            t.up,
                            t.down
                        )
                    })
                    .collect();
                format!(
                    "face: {} eyes found in the {}x{} face chart; {}",
                    eyes.len(),
                    self.crop[2],
                    self.crop[3],
                    eyes.join("; ")
                )
            }
            FaceOutcome::Unavailable(r, m) => format!("face: no face layers ({r:?}: {m})"),
        }
    }
}

/// Calls `f(pixel, barycentrics)` for every pixel of the crop `[x0, y0, w, h]` (texels of a `sf`-texel
/// texture) whose centre triangle `t` of `mesh` covers in UV space (edges included).
fn crop_texels(mesh: &Mesh, t: u32, crop: [u32; 4], sf: f32, mut f: impl FnMut(usize, [f32; 3])) {
    let [x0, y0, w, h] = crop.map(|v| v as usize);
    let v = [0, 1, 2].map(|k| mesh.indices[3 * t as usize + k] as usize);
    let q = v.map(|i| {
        [
            mesh.uvs[i][0] * sf - x0 as f32,
            mesh.uvs[i][1] * sf - y0 as f32,
        ]
    });
    let area =
        (q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]);
    if area.abs() < 1e-12 {
        return;
    }
    let lo = [0, 1].map(|a| q.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min));
    let hi = [0, 1].map(|a| q.iter().map(|p| p[a]).fold(f32::NEG_INFINITY, f32::max));
    for y in (lo[1].floor().max(0.0) as usize)..(hi[1].ceil().max(0.0) as usize).min(h) {
        for x in (lo[0].floor().max(0.0) as usize)..(hi[0].ceil().max(0.0) as usize).min(w) {
            let c = [x as f32 + 0.5, y as f32 + 0.5];
            let e = |a: [f32; 2], b: [f32; 2]| {
                ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])) / area
            };
            let b = [e(q[1], q[2]), e(q[2], q[0]), e(q[0], q[1])];
            if b.iter().all(|&x| x >= -1e-5) {
                f(y * w + x, b);
            }
        }
    }
}

/// Decomposes the face chart's square of `tex` (the body layer's textures for `mesh`, whose atlas has
/// `chart`).
pub fn face_layers(mesh: &Mesh, chart: &FaceChart, tex: &LayerTextures) -> Result<FaceResult> {
    let size = tex.base_color.width;
    let sf = size as f32;
    if tex.base_color.height != size || tex.classes.len() != (size * size) as usize {
        return Err(Error::internal(format!(
            "face layers: a {}x{} base colour texture with {} texel classes",
            tex.base_color.width,
            tex.base_color.height,
            tex.classes.len()
        )));
    }
    let r = chart.rect;
    let x0 = ((r[0] * sf).floor().max(0.0) as u32).min(size - 1);
    let y0 = ((r[1] * sf).floor().max(0.0) as u32).min(size - 1);
    let x1 = ((r[2] * sf).ceil() as u32).clamp(x0 + 1, size);
    let y1 = ((r[3] * sf).ceil() as u32).clamp(y0 + 1, size);
    let (w, h) = ((x1 - x0) as usize, (y1 - y0) as usize);
    // Depth (output-frame z) at every crop texel centre that a chart triangle covers.
    let mut depth = vec![f32::NAN; w * h];
    for &t in &chart.triangles {
        let z = [0, 1, 2].map(|k| mesh.positions[mesh.indices[3 * t as usize + k] as usize][2]);
        crop_texels(mesh, t, [x0, y0, w as u32, h as u32], sf, |p, b| {
            depth[p] = b[0] * z[0] + b[1] * z[1] + b[2] * z[2];
        });
    }
    let covered: Vec<bool> = depth.iter().map(|d| d.is_finite()).collect();
    let mut rgba = vec![0u8; 4 * w * h];
    let mut classes = vec![255u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if !covered[p] {
                continue;
            }
            let k = (y0 as usize + y) * size as usize + x0 as usize + x;
            rgba[4 * p..4 * p + 3].copy_from_slice(&tex.base_color.rgba[4 * k..4 * k + 3]);
            rgba[4 * p + 3] = 255;
            classes[p] = tex.classes[k];
        }
    }
    // Crop pixel (x, y) and depth z (output frame) to the model frame (x, y, z) = (z_out, x_out, y_out),
    // with x_out = ((x0 + x) / S - offset_u) / scale and y_out = (offset_v - (y0 + y) / S) / scale.
    let k = 1.0 / (sf * chart.scale);
    let m = [
        [0.0, 0.0, 1.0, 0.0],
        [
            k,
            0.0,
            0.0,
            (x0 as f32 / sf - chart.offset[0]) / chart.scale,
        ],
        [
            0.0,
            -k,
            0.0,
            (chart.offset[1] - y0 as f32 / sf) / chart.scale,
        ],
    ];
    let input = FaceInput {
        width: w as u32,
        height: h as u32,
        rgba: &rgba,
        classes: Some(&classes),
        projection: Some((m, &depth)),
    };
    let outcome = face::decompose(&input)?;
    let crop = [x0, y0, w as u32, h as u32];
    let input = CropInput {
        rgba,
        classes,
        projection: m,
        depth,
    };
    Ok(finish(mesh, chart, outcome, crop, size, covered, input))
}

/// The face result of `outcome` (layers at the crop's size): UV numbers of the gaze contract moved to the
/// body layer's UV space, the model-frame eye centres to the output frame, and the primitives and the
/// eye-mask texture built. The classical and the external path share it.
fn finish(
    mesh: &Mesh,
    chart: &FaceChart,
    mut outcome: FaceOutcome,
    crop: [u32; 4],
    size: u32,
    covered: Vec<bool>,
    input: CropInput,
) -> FaceResult {
    let [x0, y0, w, h] = crop;
    let sf = size as f32;
    let mut eye_centres = Vec::new();
    if let FaceOutcome::Layers(l) = &mut outcome {
        // UV numbers of the crop to the body layer's UV space.
        let (fw, fh) = (w as f32, h as f32);
        for e in &mut l.gaze.eyes {
            e.eye_centre_uv = [
                (x0 as f32 + e.eye_centre_px[0]) / sf,
                (y0 as f32 + e.eye_centre_px[1]) / sf,
            ];
            e.iris_centre_uv = [
                (x0 as f32 + e.iris_centre_px[0]) / sf,
                (y0 as f32 + e.iris_centre_px[1]) / sf,
            ];
            e.iris_semi_axes_uv = [e.iris_semi_axes_px[0] / sf, e.iris_semi_axes_px[1] / sf];
            for (map, f) in [
                (&mut e.horizontal_outer, fw),
                (&mut e.horizontal_inner, fw),
                (&mut e.vertical_up, fh),
                (&mut e.vertical_down, fh),
            ] {
                map.output_scale *= f / sf;
            }
            if let Some(p) = e.eye_centre_model {
                eye_centres.push(model_to_output(p));
            }
        }
    }
    let (iris, brow_lash, eye_mask) = match &outcome {
        FaceOutcome::Layers(l) => (
            primitive(
                mesh,
                chart,
                crop,
                size,
                &|p| l.eye_mask[p] != 0,
                &l.iris,
                IRIS_LIFT,
            ),
            primitive(
                mesh,
                chart,
                crop,
                size,
                &|p| l.brow_lash[4 * p + 3] != 0,
                &l.brow_lash,
                BROW_LASH_LIFT,
            ),
            Some(place_mask(&l.eye_mask, crop, size)),
        ),
        FaceOutcome::Unavailable(..) => (None, None, None),
    };
    FaceResult {
        outcome,
        crop,
        texture_size: size,
        eye_centres,
        covered,
        iris,
        brow_lash,
        eye_mask,
        input,
    }
}

/// A crop-sized R8 mask placed at the crop of a `size`-texel square (0 elsewhere).
fn place_mask(mask: &[u8], crop: [u32; 4], size: u32) -> MaskImage {
    let [x0, y0, w, h] = crop.map(|v| v as usize);
    let mut texels = vec![0u8; (size * size) as usize];
    for y in 0..h {
        let k = (y0 + y) * size as usize + x0;
        texels[k..k + w].copy_from_slice(&mask[y * w..(y + 1) * w]);
    }
    MaskImage {
        width: size,
        height: size,
        texels,
    }
}

/// The face-chart triangles covering a crop pixel where `under` holds, lifted `lift` along the vertex
/// normals, with `layer` (crop-sized RGBA) placed at the crop of a body-sized image; `None` if no
/// triangle qualifies.
fn primitive(
    mesh: &Mesh,
    chart: &FaceChart,
    crop: [u32; 4],
    size: u32,
    under: &dyn Fn(usize) -> bool,
    layer: &[u8],
    lift: f32,
) -> Option<FacePrimitive> {
    let sf = size as f32;
    let mut out = Mesh::default();
    let mut copy = std::collections::HashMap::new();
    for &t in &chart.triangles {
        let mut hit = false;
        crop_texels(mesh, t, crop, sf, |p, _| hit |= under(p));
        if !hit {
            continue;
        }
        for k in 0..3 {
            let v = mesh.indices[3 * t as usize + k];
            let i = *copy.entry(v).or_insert_with(|| {
                let vi = v as usize;
                let (p, n) = (mesh.positions[vi], mesh.normals[vi]);
                out.positions.push([0, 1, 2].map(|a| p[a] + lift * n[a]));
                out.normals.push(n);
                out.colors.push(mesh.colors[vi]);
                out.uvs.push(mesh.uvs[vi]);
                out.weld.push(v);
                out.positions.len() as u32 - 1
            });
            out.indices.push(i);
        }
    }
    if out.indices.is_empty() {
        return None;
    }
    let [x0, y0, w, h] = crop.map(|v| v as usize);
    let mut rgba = vec![0u8; 4 * (size * size) as usize];
    for y in 0..h {
        let k = 4 * ((y0 + y) * size as usize + x0);
        rgba[k..k + 4 * w].copy_from_slice(&layer[4 * y * w..4 * (y + 1) * w]);
    }
    Some(FacePrimitive {
        mesh: out,
        image: Image {
            width: size,
            height: size,
            rgba,
        },
    })
}

/// Writes the face layers' `base_skin` (clean eye whites, no iris, brows or lash lines) into the body's
/// base colour texture where a face-chart triangle covers the texel.
pub fn merge_base_skin(face: &FaceResult, base_color: &mut Image) {
    let Some(l) = face.layers() else { return };
    let [x0, y0, w, h] = face.crop.map(|v| v as usize);
    let size = face.texture_size as usize;
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if face.covered[p] && l.base_skin[4 * p + 3] != 0 {
                let k = 4 * ((y0 + y) * size + x0 + x);
                base_color.rgba[k..k + 3].copy_from_slice(&l.base_skin[4 * p..4 * p + 3]);
            }
        }
    }
}
