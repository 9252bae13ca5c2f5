//! The classical face decomposition from a front image and its class map; see [`decompose`].

use super::color::{delta_e, kmeans, srgb8_to_lab, Lab};
use super::gaze::{
    travel, EyeGaze, GazeContract, RangeMap, SUGGESTED_PITCH_DEG, SUGGESTED_YAW_DEG,
};
use super::regions::{Component, Mask};
use crate::{Error, Result};

/// Eyes are hidden (rather than absent) when hair covers more than this share of the upper half of the
/// face-skin box.
pub const HIDDEN_HAIR_SHARE: f32 = 0.2;
/// Eyes sit in the upper part of the face region: above this share of its height from the top.
pub const UPPER_FACE: f32 = 0.6;
/// Class value of face skin in a class map (the semantic class 1 of the field).
pub const CLASS_FACE: u8 = 1;
/// Class value of hair in a class map.
pub const CLASS_HAIR: u8 = 0;
/// A pixel differs from the skin colour when its CIE76 distance to it exceeds this.
pub const SKIN_DELTA_E: f32 = 12.0;
/// A pixel lighter than [`SCLERA_MIN_L`] with a chroma below this (and below 0.6 x the skin's) that is at
/// least [`WHITE_DELTA_E`] from the skin is an eye-white mark.
pub const WHITE_CHROMA: f32 = 6.0;
/// See [`WHITE_CHROMA`].
pub const WHITE_DELTA_E: f32 = 3.0;
/// An eye white is a colour cluster at least this light (L*) ...
pub const SCLERA_MIN_L: f32 = 65.0;
/// ... holding at least this share of the eye's pixels.
pub const SCLERA_MIN_SHARE: f32 = 0.05;

/// The input: a front image (RGBA8, straight alpha, row-major) and optionally its class map (one byte a
/// pixel: 0 hair, 1 face skin, 2 body skin, 3 cloth, anything else background) and the pixel -> model
/// transform with per-pixel depth (for the 3D eye centres).
#[derive(Debug, Clone, Copy)]
pub struct FaceInput<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `4 * width * height` bytes.
    pub rgba: &'a [u8],
    /// `width * height` class bytes; without it the face is the largest region of the most common
    /// opaque colour (so the image should be a face crop).
    pub classes: Option<&'a [u8]>,
    /// Row-major 3x4 matrix taking `(x, y, depth, 1)` (pixel coordinates, centres at `i + 0.5`) to the
    /// model frame, and the depth of each pixel.
    pub projection: Option<([[f32; 4]; 3], &'a [f32])>,
}

/// Why the face layers are unavailable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Unavailable {
    /// No face-skin region in the image.
    NoFace,
    /// Symmetric eye-like marks were found, but no eye white: the eyes are closed.
    EyesClosed,
    /// Hair covers the upper face where the eyes would be.
    EyesHidden,
    /// No pair of eyes was found.
    NoEyes,
}

/// The face layers, all at the input's size (RGBA8 straight alpha unless noted).
#[derive(Debug, Clone)]
pub struct FaceLayers {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Face skin with clean eye whites (opaque on the face region, transparent elsewhere).
    pub base_skin: Vec<u8>,
    /// Iris, pupil and highlights, transparent elsewhere; the parts the lids hide are filled with the
    /// iris colour inside the fitted ellipse.
    pub iris: Vec<u8>,
    /// Brows and lash lines, transparent elsewhere.
    pub brow_lash: Vec<u8>,
    /// R8 eye-opening mask (255 inside, lash lines included: the brow/lash overlay covers those).
    pub eye_mask: Vec<u8>,
    /// The gaze contract.
    pub gaze: GazeContract,
}

/// The outcome of a decomposition: layers, or why there are none.
#[derive(Debug, Clone)]
pub enum FaceOutcome {
    /// The layers and the gaze contract.
    Layers(Box<FaceLayers>),
    /// No layers, with the reason and a message.
    Unavailable(Unavailable, String),
}

impl FaceOutcome {
    /// The gaze contract this outcome implies (`available = false` with the reason when unavailable).
    pub fn gaze(&self, width: u32, height: u32) -> GazeContract {
        match self {
            FaceOutcome::Layers(l) => l.gaze.clone(),
            FaceOutcome::Unavailable(r, m) => GazeContract {
                available: false,
                reason: Some(format!("{r:?}: {m}")),
                image_size: [width, height],
                suggested_yaw_deg: SUGGESTED_YAW_DEG,
                suggested_pitch_deg: SUGGESTED_PITCH_DEG,
                eyes: Vec::new(),
            },
        }
    }
}

/// What one eye decomposes into (linear pixel indices).
struct Eye {
    /// The eye's region: its painted pixels with holes filled.
    region: Mask,
    lash: Vec<usize>,
    iris: Vec<usize>,
    iris_ellipse: Ellipse,
    sclera_rgb: [u8; 3],
    iris_rgb: [u8; 3],
    centroid: [f32; 2],
    image_right: bool,
}

/// An axis-aligned ellipse, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    /// Centre.
    pub centre: [f32; 2],
    /// Semi-axes (horizontal, vertical).
    pub semi_axes: [f32; 2],
}

impl Ellipse {
    /// Whether the pixel centre of `(x, y)` is inside.
    pub fn contains(&self, x: usize, y: usize) -> bool {
        let dx = (x as f32 + 0.5 - self.centre[0]) / self.semi_axes[0];
        let dy = (y as f32 + 0.5 - self.centre[1]) / self.semi_axes[1];
        dx * dx + dy * dy < 1.0
    }
}

/// Decomposes a front image into the face layers (see the module docs of [`crate::face`]).
///
/// Errors name the offending value for malformed input (sizes, buffer lengths); an image in which no open
/// eyes can be found is not an error but [`FaceOutcome::Unavailable`] with the reason.
pub fn decompose(input: &FaceInput<'_>) -> Result<FaceOutcome> {
    let (w, h) = (input.width as usize, input.height as usize);
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(Error::invalid(format!(
            "face image size {}x{}: each side must be 1..=16384 pixels",
            input.width, input.height
        )));
    }
    if input.rgba.len() != 4 * w * h {
        return Err(Error::invalid(format!(
            "face image: {} bytes of RGBA8 for {}x{} (expected {})",
            input.rgba.len(),
            w,
            h,
            4 * w * h
        )));
    }
    if let Some(c) = input.classes {
        if c.len() != w * h {
            return Err(Error::invalid(format!(
                "face class map: {} bytes for a {}x{} image (expected {})",
                c.len(),
                w,
                h,
                w * h
            )));
        }
    }
    if let Some((_, d)) = input.projection {
        if d.len() != w * h {
            return Err(Error::invalid(format!(
                "face depth map: {} values for a {}x{} image (expected {})",
                d.len(),
                w,
                h,
                w * h
            )));
        }
    }
    let n = w * h;
    let rgb = |p: usize| {
        [
            input.rgba[4 * p],
            input.rgba[4 * p + 1],
            input.rgba[4 * p + 2],
        ]
    };
    let opaque = |p: usize| input.rgba[4 * p + 3] >= 128;
    let lab: Vec<Lab> = (0..n).map(|p| srgb8_to_lab(rgb(p))).collect();

    // The face region and its skin colour.
    let (face, skin_lab) = match face_region(input, &lab, &opaque) {
        Some(f) => f,
        None => {
            return Ok(FaceOutcome::Unavailable(
                Unavailable::NoFace,
                "no face-skin pixels (class 1) in the image".into(),
            ))
        }
    };
    let face_comp = face.components(false).swap_remove(0);
    // Eye whites can be close to a pale skin: whiter-than-skin pixels (lower chroma, light) are marks too.
    let marks = skin_marks(&lab, &face, skin_lab);
    let min_area = ((face_comp.pixels.len() as f32 * 0.0005) as usize).max(8);
    let comps: Vec<Component> = marks
        .components(true)
        .into_iter()
        .filter(|c| c.pixels.len() >= min_area)
        .collect();

    // Symmetric pairs about the face's centre column, at one height, of like size.
    let face_w = face_comp.w() as f32;
    let cx = face_comp.centroid[0];
    let mut pairs = Vec::new();
    for (i, a) in comps.iter().enumerate() {
        for (j, b) in comps.iter().enumerate() {
            if a.centroid[0] >= b.centroid[0] || a.x1 >= b.x0 {
                continue;
            }
            let mid = 0.5 * (a.centroid[0] + b.centroid[0]);
            let dy = (a.centroid[1] - b.centroid[1]).abs();
            let ratio = a.pixels.len() as f32 / b.pixels.len() as f32;
            let upper = 0.5 * (a.centroid[1] + b.centroid[1])
                < face_comp.y0 as f32 + UPPER_FACE * face_comp.h() as f32;
            if upper
                && (mid - cx).abs() < 0.12 * face_w
                && dy < 0.5 * a.h().max(b.h()) as f32 + 1.0
                && (0.5..=2.0).contains(&ratio)
            {
                pairs.push((i, j));
            }
        }
    }
    let mut best: Option<(usize, usize, usize)> = None;
    let mut closed = false;
    for &(i, j) in &pairs {
        let open_a = has_sclera(&comps[i], &lab);
        let open_b = has_sclera(&comps[j], &lab);
        if open_a && open_b {
            let area = comps[i].pixels.len() + comps[j].pixels.len();
            if best.is_none_or(|b| area > b.2) {
                best = Some((i, j, area));
            }
        } else if comps[i].w() >= 2 * comps[i].h() && comps[j].w() >= 2 * comps[j].h() {
            // Wide, thin marks without an eye white: lash lines of closed eyes (or brows).
            closed = true;
        }
    }
    let Some((ia, ib, _)) = best else {
        if let Some(cls) = input.classes {
            // Hair over the upper half of the box of all face-skin pixels, where the eyes would be.
            let (mut x0, mut x1, mut y0, mut y1) = (w, 0, h, 0);
            for p in (0..n).filter(|&p| cls[p] == CLASS_FACE) {
                let (x, y) = (p % w, p / w);
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
            let y1 = y0 + (y1 - y0) / 2;
            let mut hair = 0usize;
            let mut total = 0usize;
            for y in y0..=y1 {
                for x in x0..=x1 {
                    total += 1;
                    hair += (cls[y * w + x] == CLASS_HAIR) as usize;
                }
            }
            if hair as f32 > HIDDEN_HAIR_SHARE * total as f32 {
                return Ok(FaceOutcome::Unavailable(
                    Unavailable::EyesHidden,
                    format!(
                        "hair covers {:.0}% of the upper face (rows {y0}..={y1}, columns {x0}..={x1})",
                        100.0 * hair as f32 / total as f32
                    ),
                ));
            }
        }
        if closed {
            return Ok(FaceOutcome::Unavailable(
                Unavailable::EyesClosed,
                "a symmetric pair of dark lines but no eye white: the eyes are closed".into(),
            ));
        }
        return Ok(FaceOutcome::Unavailable(
            Unavailable::NoEyes,
            format!(
                "no symmetric pair of eyes with eye whites among {} marks on the face",
                comps.len()
            ),
        ));
    };

    let mut eyes = Vec::new();
    for (k, &ci) in [ia, ib].iter().enumerate() {
        match split_eye(&comps[ci], &lab, &rgb, w, h, k == 1) {
            Ok(e) => eyes.push(e),
            Err(msg) => return Ok(FaceOutcome::Unavailable(Unavailable::NoEyes, msg)),
        }
    }

    // Brows: the other marks above an eye, within its width, without an eye white.
    let mut brows = Vec::new();
    for (k, c) in comps.iter().enumerate() {
        if k == ia || k == ib {
            continue;
        }
        for &e in &[ia, ib] {
            let eye = &comps[e];
            let above = c.centroid[1] < eye.y0 as f32
                && c.centroid[1] > eye.y0 as f32 - 2.5 * eye.h() as f32;
            let over = (c.centroid[0] - eye.centroid[0]).abs() < eye.w() as f32;
            if above && over {
                brows.extend_from_slice(&c.pixels);
                break;
            }
        }
    }

    // Skin colour for the inpainting: the median of the face's unmarked pixels.
    let skin_rgb = median_rgb((0..n).filter(|&p| face.bits[p] && !marks.bits[p]).map(rgb));

    let mut base_skin = vec![0u8; 4 * n];
    let mut iris = vec![0u8; 4 * n];
    let mut brow_lash = vec![0u8; 4 * n];
    let mut eye_mask = vec![0u8; n];
    for p in 0..n {
        let c = rgb(p);
        base_skin[4 * p..4 * p + 3].copy_from_slice(&c);
        iris[4 * p..4 * p + 3].copy_from_slice(&c);
        brow_lash[4 * p..4 * p + 3].copy_from_slice(&c);
        if face.bits[p] {
            base_skin[4 * p + 3] = 255;
        }
    }
    let put = |buf: &mut [u8], p: usize, c: [u8; 3]| {
        buf[4 * p..4 * p + 3].copy_from_slice(&c);
        buf[4 * p + 3] = 255;
    };
    for &p in &brows {
        put(&mut base_skin, p, skin_rgb);
        put(&mut brow_lash, p, rgb(p));
    }
    for e in &eyes {
        for (p, m) in eye_mask.iter_mut().enumerate() {
            if e.region.bits[p] {
                *m = 255;
                put(&mut base_skin, p, e.sclera_rgb);
            }
        }
        for &p in &e.lash {
            put(&mut base_skin, p, skin_rgb);
            put(&mut brow_lash, p, rgb(p));
        }
        let mut visible = Mask::of(w, h, &e.iris);
        for &p in &e.iris {
            put(&mut iris, p, rgb(p));
        }
        // What the lids hide of the fitted ellipse: the iris colour, so a moving iris shows no gap.
        let el = e.iris_ellipse;
        let lash = Mask::of(w, h, &e.lash);
        let (xa, xb) = span(el.centre[0], el.semi_axes[0], w);
        let (ya, yb) = span(el.centre[1], el.semi_axes[1], h);
        for y in ya..yb {
            for x in xa..xb {
                let p = y * w + x;
                if el.contains(x, y) && !visible.bits[p] && (lash.bits[p] || !e.region.bits[p]) {
                    put(&mut iris, p, e.iris_rgb);
                    visible.bits[p] = true;
                }
            }
        }
    }

    let shapes: Vec<EyeShape> = eyes
        .into_iter()
        .map(|e| EyeShape {
            region: e.region,
            ellipse: e.iris_ellipse,
            centroid: e.centroid,
            image_right: e.image_right,
        })
        .collect();
    let gaze = gaze_contract(&shapes, &iris, w, h, input.projection);
    Ok(FaceOutcome::Layers(Box::new(FaceLayers {
        width: input.width,
        height: input.height,
        base_skin,
        iris,
        brow_lash,
        eye_mask,
        gaze,
    })))
}

/// One eye's opening and fitted iris, what the gaze contract is computed from.
#[derive(Debug, Clone)]
pub struct EyeShape {
    /// The eye opening (lash line included).
    pub region: Mask,
    /// The fitted iris ellipse, pixels.
    pub ellipse: Ellipse,
    /// Centroid of the opening, pixels.
    pub centroid: [f32; 2],
    /// Whether this is the eye on the image's right.
    pub image_right: bool,
}

/// The gaze contract of `eyes` (image-left first) over the `w x h` RGBA8 `iris` layer: each eye's travel
/// (every iris texel with alpha > 0 inside its opening stays inside), its range maps, its centres in pixels
/// and UV of the image, and its model-frame centre through `projection` (see [`FaceInput::projection`]).
/// Both the classical decomposition and [`super::external`] use it.
pub fn gaze_contract(
    eyes: &[EyeShape],
    iris: &[u8],
    w: usize,
    h: usize,
    projection: Option<([[f32; 4]; 3], &[f32])>,
) -> GazeContract {
    let n = w * h;
    let mut gaze_eyes = Vec::new();
    for e in eyes {
        let pts: Vec<(i64, i64)> = (0..n)
            .filter(|&p| iris[4 * p + 3] != 0 && e.region.bits[p])
            .map(|p| ((p % w) as i64, (p / w) as i64))
            .collect();
        let inside = |x: i64, y: i64| e.region.at(x, y);
        let t = travel(&pts, &inside, w as i64, h as i64, w.max(h) as u32);
        let (fw, fh) = (w as f32, h as f32);
        let model = projection.map(|(m, depth)| {
            let (x, y) = (e.centroid[0], e.centroid[1]);
            let p = (y as usize).min(h - 1) * w + (x as usize).min(w - 1);
            let d = depth[p];
            let mut o = [0.0f32; 3];
            for (k, ok) in o.iter_mut().enumerate() {
                *ok = m[k][0] * x + m[k][1] * y + m[k][2] * d + m[k][3];
            }
            o
        });
        let (outward, inward) = if e.image_right {
            (t.right, t.left)
        } else {
            (t.left, t.right)
        };
        let hmap = |px: u32| RangeMap {
            input_max_deg: SUGGESTED_YAW_DEG,
            output_scale: px as f32 / fw,
        };
        let vmap = |px: u32| RangeMap {
            input_max_deg: SUGGESTED_PITCH_DEG,
            output_scale: px as f32 / fh,
        };
        gaze_eyes.push(EyeGaze {
            image_right: e.image_right,
            eye_centre_px: e.centroid,
            eye_centre_uv: [e.centroid[0] / fw, e.centroid[1] / fh],
            eye_centre_model: model.filter(|p| p.iter().all(|v| v.is_finite())),
            iris_centre_px: e.ellipse.centre,
            iris_semi_axes_px: e.ellipse.semi_axes,
            iris_centre_uv: [e.ellipse.centre[0] / fw, e.ellipse.centre[1] / fh],
            iris_semi_axes_uv: [e.ellipse.semi_axes[0] / fw, e.ellipse.semi_axes[1] / fh],
            travel_px: t,
            horizontal_outer: hmap(outward),
            horizontal_inner: hmap(inward),
            vertical_up: vmap(t.up),
            vertical_down: vmap(t.down),
        });
    }
    GazeContract {
        available: true,
        reason: None,
        image_size: [w as u32, h as u32],
        suggested_yaw_deg: SUGGESTED_YAW_DEG,
        suggested_pitch_deg: SUGGESTED_PITCH_DEG,
        eyes: gaze_eyes,
    }
}

/// The marks on the face: pixels of `face` more than [`SKIN_DELTA_E`] from the skin colour, or whiter
/// than the skin (eye whites can be close to a pale skin: lighter than [`SCLERA_MIN_L`], lower chroma)
/// and at least [`WHITE_DELTA_E`] from it.
pub fn skin_marks(lab: &[Lab], face: &Mask, skin_lab: Lab) -> Mask {
    let skin_chroma = chroma(skin_lab);
    let white = |c: Lab| c[0] >= SCLERA_MIN_L && chroma(c) < WHITE_CHROMA.min(0.6 * skin_chroma);
    Mask::from_fn(face.width, face.height, |p| {
        let d = delta_e(lab[p], skin_lab);
        face.bits[p] && (d > SKIN_DELTA_E || (white(lab[p]) && d > WHITE_DELTA_E))
    })
}

/// The most common colour among the pixels where `cand` holds (binned by 4 L*a*b* units; the mean of
/// the fullest bin), `None` if there are none.
pub fn skin_mode(lab: &[Lab], cand: &dyn Fn(usize) -> bool) -> Option<Lab> {
    let mut bins = std::collections::HashMap::<[i32; 3], (usize, [f64; 3])>::new();
    for p in (0..lab.len()).filter(|&p| cand(p)) {
        let key = lab[p].map(|v| (v / 4.0).floor() as i32);
        let e = bins.entry(key).or_insert((0, [0.0; 3]));
        e.0 += 1;
        for (acc, v) in e.1.iter_mut().zip(lab[p]) {
            *acc += v as f64;
        }
    }
    let (_, (count, sum)) = bins.into_iter().max_by_key(|(k, v)| (v.0, *k))?;
    Some(sum.map(|s| (s / count as f64) as f32))
}

/// The face region of a class map: the largest 4-connected region of opaque (`rgba` alpha >= 128)
/// face-skin pixels ([`CLASS_FACE`]) with its holes filled where the class map says face skin; `None`
/// without face-skin pixels.
pub fn class_face_mask(classes: &[u8], rgba: &[u8], w: usize, h: usize) -> Option<Mask> {
    let region = Mask::from_fn(w, h, |p| classes[p] == CLASS_FACE && rgba[4 * p + 3] >= 128);
    let largest = region.components(false).into_iter().next()?;
    let filled = Mask::of(w, h, &largest.pixels).filled();
    Some(Mask::from_fn(w, h, |p| {
        filled.bits[p] && classes[p] == CLASS_FACE
    }))
}

/// Pixel range `[a, b)` covering `c +- r`, clipped to `0..n`.
fn span(c: f32, r: f32, n: usize) -> (usize, usize) {
    let a = (c - r - 1.0).floor().max(0.0) as usize;
    let b = ((c + r + 1.0).ceil().max(0.0) as usize).min(n);
    (a.min(n), b)
}

/// The face mask (largest face-skin region with its holes filled) and the skin colour.
fn face_region(
    input: &FaceInput<'_>,
    lab: &[Lab],
    opaque: &dyn Fn(usize) -> bool,
) -> Option<(Mask, Lab)> {
    let (w, h) = (input.width as usize, input.height as usize);
    match input.classes {
        Some(cls) => {
            let skin = skin_mode(lab, &|p| cls[p] == CLASS_FACE && opaque(p))?;
            Some((class_face_mask(cls, input.rgba, w, h)?, skin))
        }
        None => {
            let skin = skin_mode(lab, opaque)?;
            let cand = Mask::from_fn(w, h, |p| opaque(p) && delta_e(lab[p], skin) <= SKIN_DELTA_E);
            let largest = cand.components(false).into_iter().next()?;
            Some((Mask::of(w, h, &largest.pixels).filled(), skin))
        }
    }
}

fn has_sclera(c: &Component, lab: &[Lab]) -> bool {
    let light = c
        .pixels
        .iter()
        .filter(|&&p| lab[p][0] >= SCLERA_MIN_L && chroma(lab[p]) < 2.0 * WHITE_CHROMA)
        .count();
    light as f32 >= SCLERA_MIN_SHARE * c.pixels.len() as f32
}

fn chroma(c: Lab) -> f32 {
    (c[1] * c[1] + c[2] * c[2]).sqrt()
}

fn median_rgb(it: impl Iterator<Item = [u8; 3]>) -> [u8; 3] {
    let mut ch: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for c in it {
        for k in 0..3 {
            ch[k].push(c[k]);
        }
    }
    let mut out = [0u8; 3];
    for k in 0..3 {
        if !ch[k].is_empty() {
            ch[k].sort_unstable();
            out[k] = ch[k][ch[k].len() / 2];
        }
    }
    out
}

/// Splits one eye's marks into lash line, iris (with pupil and highlights) and sclera, and fits the iris.
fn split_eye(
    c: &Component,
    lab: &[Lab],
    rgb: &dyn Fn(usize) -> [u8; 3],
    w: usize,
    h: usize,
    image_right: bool,
) -> std::result::Result<Eye, String> {
    let colors: Vec<Lab> = c.pixels.iter().map(|&p| lab[p]).collect();
    let mut by_l: Vec<Lab> = colors.clone();
    by_l.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let init = [by_l[0], by_l[by_l.len() / 2], by_l[by_l.len() - 1]];
    let (centres, assign) = kmeans(&colors, &init, 20);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| centres[a][0].total_cmp(&centres[b][0]));
    let (dark, mid, light) = (order[0], order[1], order[2]);
    let cluster = |k: usize| -> Vec<usize> {
        c.pixels
            .iter()
            .zip(&assign)
            .filter(|(_, &a)| a == k)
            .map(|(&p, _)| p)
            .collect()
    };
    let dark_px = cluster(dark);
    // The lash line: dark pixels joined to the top quarter of the eye.
    let top = c.y0 + c.h().div_ceil(4);
    let dark_mask = Mask::of(w, h, &dark_px);
    let mut lash = Vec::new();
    let mut pupil = Vec::new();
    for comp in dark_mask.components(true) {
        if comp.y0 < top {
            lash.extend(comp.pixels);
        } else {
            pupil.extend(comp.pixels);
        }
    }
    let mut iris_px = cluster(mid);
    let iris_only = iris_px.clone();
    iris_px.extend(&pupil);
    let iris_mask = Mask::of(w, h, &iris_px);
    let Some(iris_comp) = iris_mask.components(true).into_iter().next() else {
        return Err(format!(
            "eye at ({:.0}, {:.0}): no iris colour",
            c.centroid[0], c.centroid[1]
        ));
    };
    // Fill the iris' holes (highlights) inside the eye, not through the lash.
    let iris_filled = Mask::of(w, h, &iris_comp.pixels).filled();
    let lash_mask = Mask::of(w, h, &lash);
    let region = Mask::of(w, h, &c.pixels).filled();
    let iris: Vec<usize> = (0..w * h)
        .filter(|&p| iris_filled.bits[p] && region.bits[p] && !lash_mask.bits[p])
        .collect();
    let iris_m = Mask::of(w, h, &iris);
    let iris_ellipse = fit_iris(&iris, &region, &lash_mask, c.w() as f32, c.h() as f32);
    let sclera: Vec<usize> = cluster(light)
        .into_iter()
        .filter(|&p| !iris_m.bits[p])
        .collect();
    if sclera.is_empty() {
        return Err(format!(
            "eye at ({:.0}, {:.0}): no eye white beside the iris",
            c.centroid[0], c.centroid[1]
        ));
    }
    Ok(Eye {
        centroid: centroid(&region),
        region,
        sclera_rgb: median_rgb(sclera.iter().map(|&p| rgb(p))),
        iris_rgb: median_rgb(iris_only.iter().map(|&p| rgb(p))),
        lash,
        iris,
        iris_ellipse,
        image_right,
    })
}

/// Centroid of a mask's set pixels (pixel centres at `i + 0.5`).
pub fn centroid(m: &Mask) -> [f32; 2] {
    let (mut sx, mut sy, mut n) = (0.0f64, 0.0f64, 0usize);
    for (p, &b) in m.bits.iter().enumerate() {
        if b {
            sx += (p % m.width) as f64 + 0.5;
            sy += (p / m.width) as f64 + 0.5;
            n += 1;
        }
    }
    [(sx / n.max(1) as f64) as f32, (sy / n.max(1) as f64) as f32]
}

/// The iris ellipse of one eye: a least-squares fit ([`fit_axis_ellipse`]) to the edge between the visible
/// `iris` pixels and the rest of the eye opening `region` (the edge under the `lash` line is left out),
/// kept when its semi-axes are under `max_w` and `1.5 max_h` and its centre is within the moments
/// ellipse's semi-axes of the moments centre; otherwise the moments ellipse of the pixels.
pub fn fit_iris(iris: &[usize], region: &Mask, lash: &Mask, max_w: f32, max_h: f32) -> Ellipse {
    let w = region.width;
    let iris_m = Mask::of(w, region.height, iris);
    // Edge points between iris and eye white: midpoints of 4-neighbour pairs.
    let mut edge = Vec::new();
    for &p in iris {
        let (x, y) = ((p % w) as i64, (p / w) as i64);
        for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (x + dx, y + dy);
            if region.at(nx, ny) && !iris_m.at(nx, ny) && !lash.at(nx, ny) {
                edge.push([
                    x as f32 + 0.5 + 0.5 * dx as f32,
                    y as f32 + 0.5 + 0.5 * dy as f32,
                ]);
            }
        }
    }
    let moments = moments_ellipse(iris, w);
    fit_axis_ellipse(&edge)
        .filter(|e| {
            e.semi_axes[0] < max_w
                && e.semi_axes[1] < 1.5 * max_h
                && (e.centre[0] - moments.centre[0]).abs() < moments.semi_axes[0]
                && (e.centre[1] - moments.centre[1]).abs() < moments.semi_axes[1]
        })
        .unwrap_or(moments)
}

/// The axis-aligned ellipse with the same area centroid and second moments as a pixel set.
fn moments_ellipse(pixels: &[usize], w: usize) -> Ellipse {
    let n = pixels.len().max(1) as f64;
    let (mut sx, mut sy) = (0.0f64, 0.0f64);
    for &p in pixels {
        sx += (p % w) as f64 + 0.5;
        sy += (p / w) as f64 + 0.5;
    }
    let (mx, my) = (sx / n, sy / n);
    let (mut vx, mut vy) = (0.0f64, 0.0f64);
    for &p in pixels {
        vx += ((p % w) as f64 + 0.5 - mx).powi(2);
        vy += ((p / w) as f64 + 0.5 - my).powi(2);
    }
    // A filled ellipse has variance a^2 / 4 along each axis (plus 1/12 for the pixel grid).
    let a = (4.0 * (vx / n - 1.0 / 12.0)).max(0.25).sqrt();
    let b = (4.0 * (vy / n - 1.0 / 12.0)).max(0.25).sqrt();
    Ellipse {
        centre: [mx as f32, my as f32],
        semi_axes: [a as f32, b as f32],
    }
}

/// Least-squares fit of an axis-aligned ellipse `A x^2 + C y^2 + D x + E y = 1` (coordinates centred and
/// scaled for conditioning) to edge points; `None` with fewer than 8 points or a non-ellipse.
pub fn fit_axis_ellipse(points: &[[f32; 2]]) -> Option<Ellipse> {
    if points.len() < 8 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p[0] as f64).sum::<f64>() / n;
    let my = points.iter().map(|p| p[1] as f64).sum::<f64>() / n;
    let s = (points
        .iter()
        .map(|p| (p[0] as f64 - mx).powi(2) + (p[1] as f64 - my).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
        .max(1e-9);
    let mut ata = [[0.0f64; 4]; 4];
    let mut atb = [0.0f64; 4];
    for p in points {
        let x = (p[0] as f64 - mx) / s;
        let y = (p[1] as f64 - my) / s;
        let row = [x * x, y * y, x, y];
        for i in 0..4 {
            for j in 0..4 {
                ata[i][j] += row[i] * row[j];
            }
            atb[i] += row[i];
        }
    }
    let [a, c, d, e] = solve4(ata, atb)?;
    if !(a > 0.0 && c > 0.0) {
        return None;
    }
    let x0 = -d / (2.0 * a);
    let y0 = -e / (2.0 * c);
    let f = 1.0 + a * x0 * x0 + c * y0 * y0;
    if f.is_nan() || f <= 0.0 {
        return None;
    }
    let e = Ellipse {
        centre: [(x0 * s + mx) as f32, (y0 * s + my) as f32],
        semi_axes: [((f / a).sqrt() * s) as f32, ((f / c).sqrt() * s) as f32],
    };
    e.centre
        .iter()
        .chain(&e.semi_axes)
        .all(|v| v.is_finite())
        .then_some(e)
}

/// Gaussian elimination with partial pivoting on a 4x4 system.
fn solve4(mut m: [[f64; 4]; 4], mut b: [f64; 4]) -> Option<[f64; 4]> {
    for col in 0..4 {
        let piv = (col..4).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[piv][col].abs() < 1e-12 {
            return None;
        }
        m.swap(col, piv);
        b.swap(col, piv);
        let pivot_row = m[col];
        for r in col + 1..4 {
            let f = m[r][col] / pivot_row[col];
            for (mk, pk) in m[r][col..].iter_mut().zip(&pivot_row[col..]) {
                *mk -= f * pk;
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0f64; 4];
    for r in (0..4).rev() {
        let mut v = b[r];
        for k in r + 1..4 {
            v -= m[r][k] * x[k];
        }
        x[r] = v / m[r][r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_fit_recovers_a_sampled_ellipse() {
        let pts: Vec<[f32; 2]> = (0..40)
            .map(|i| {
                let t = i as f32 / 40.0 * std::f32::consts::TAU;
                [10.0 + 4.0 * t.cos(), 20.0 + 6.0 * t.sin()]
            })
            .collect();
        let e = fit_axis_ellipse(&pts).unwrap();
        assert!(
            (e.centre[0] - 10.0).abs() < 1e-3 && (e.centre[1] - 20.0).abs() < 1e-3,
            "{e:?}"
        );
        assert!(
            (e.semi_axes[0] - 4.0).abs() < 1e-3 && (e.semi_axes[1] - 6.0).abs() < 1e-3,
            "{e:?}"
        );
    }
}
