//! Face layers from an external model (the learned-model slot): three RGBA8 layers at the crop's size in
//! StdGEN++'s frame order (brow + lash, base skin with eye white, iris) are validated and turned into the
//! same [`FaceLayers`] the classical decomposition gives, through the same geometry code
//! ([`fit_iris`], [`gaze_contract`]).
//!
//! The eye-opening mask: the two largest opaque regions of the iris layer (alpha >= [`OPAQUE_ALPHA`],
//! 8-connected) are the irises, image-left first. Under each, the base skin must show an eye white: the
//! marks of the base skin ([`skin_marks`]: colours away from its skin colour, the most common colour of
//! the face region) that share a pixel with the iris region are that eye's sclera; the opaque regions of
//! the brow/lash layer touching the sclera (8-neighbours) are its lash line. The opening is sclera and
//! lash line with holes filled (what the classical path's opening is: the lash line is inside it, the
//! brow/lash overlay covers it). The visible iris is the iris layer's opaque pixels inside the opening and
//! off the lash line; its ellipse, the travel and the range maps follow as in the classical path. Fed the
//! classical path's own three layers, this gives back its openings, ellipses and gaze contract exactly.

use super::color::{srgb8_to_lab, Lab};
use super::decompose::{
    centroid, class_face_mask, fit_iris, gaze_contract, skin_marks, skin_mode, EyeShape, FaceInput,
    FaceLayers,
};
use super::regions::Mask;
use crate::{Error, Result};

/// A layer pixel is opaque (iris region, lash line) at this alpha or above.
pub const OPAQUE_ALPHA: u8 = 128;

/// The three layers in StdGEN++'s frame order, RGBA8 straight alpha, row-major, tightly packed, each at the
/// input's size.
#[derive(Debug, Clone, Copy)]
pub struct ExternalLayers<'a> {
    /// Brows and lash lines (alpha-masked, transparent elsewhere).
    pub brow_lash: &'a [u8],
    /// Face skin with clean eye whites: opaque (alpha 255) over the whole face region.
    pub base_skin: &'a [u8],
    /// Iris, pupil and highlights: one opaque region per eye, transparent elsewhere.
    pub iris: &'a [u8],
}

/// Validates `layers` against `input` (its size and class map give the face region; its projection the
/// model-frame eye centres) and computes the eye-opening mask, iris ellipses and gaze contract from them
/// (see the module docs). Errors name the layer, the offending value and where it is; nothing is computed
/// from a layer that fails.
///
/// The returned `base_skin` is the given one with alpha 0 outside the face region (what is merged into
/// the body's texture); `iris` and `brow_lash` are as given.
pub fn from_layers(input: &FaceInput<'_>, layers: &ExternalLayers<'_>) -> Result<FaceLayers> {
    let (w, h) = (input.width as usize, input.height as usize);
    let n = w * h;
    for (name, buf) in [
        ("brow_lash", layers.brow_lash),
        ("base_skin", layers.base_skin),
        ("iris", layers.iris),
    ] {
        if buf.len() != 4 * n {
            return Err(Error::invalid(format!(
                "face layer {name}: {} bytes of RGBA8 for the {w}x{h} crop (expected {})",
                buf.len(),
                4 * n
            )));
        }
    }
    if input.rgba.len() != 4 * n {
        return Err(Error::internal(format!(
            "face crop: {} bytes for {w}x{h}",
            input.rgba.len()
        )));
    }
    let classes = input.classes.filter(|c| c.len() == n).ok_or_else(|| {
        Error::internal("external face layers need the crop's class map of the crop's size")
    })?;
    let face = class_face_mask(classes, input.rgba, w, h).ok_or_else(|| {
        Error::invalid(
            "the face crop has no face-skin pixels (class 1): nothing to apply layers to",
        )
    })?;
    let xy = |p: usize| (p % w, p / w);

    // Base skin: opaque over the face region.
    let translucent: Vec<usize> = (0..n)
        .filter(|&p| face.bits[p] && layers.base_skin[4 * p + 3] != 255)
        .collect();
    if let Some(&p) = translucent.first() {
        let (x, y) = xy(p);
        return Err(Error::invalid(format!(
            "face layer base_skin: {} of the {} face-region pixels are not opaque (first at ({x}, {y}): \
             alpha {}); the base skin must have alpha 255 over the whole face region",
            translucent.len(),
            face.count(),
            layers.base_skin[4 * p + 3]
        )));
    }

    // The irises: the two largest opaque regions of the iris layer.
    let iris_opaque = Mask::from_fn(w, h, |p| layers.iris[4 * p + 3] >= OPAQUE_ALPHA);
    let mut irises = iris_opaque.components(true);
    if irises.len() < 2 {
        let max_alpha = (0..n).map(|p| layers.iris[4 * p + 3]).max().unwrap_or(0);
        let found = match irises.first() {
            None => format!(
                "no opaque pixel (alpha >= {OPAQUE_ALPHA}; the largest alpha is {max_alpha})"
            ),
            Some(c) => format!(
                "one opaque region ({} pixels around ({:.0}, {:.0}))",
                c.pixels.len(),
                c.centroid[0],
                c.centroid[1]
            ),
        };
        return Err(Error::invalid(format!(
            "face layer iris: {found}; it needs one opaque iris per eye (2)"
        )));
    }
    irises.truncate(2);
    irises.sort_by(|a, b| a.centroid[0].total_cmp(&b.centroid[0]));

    // The eye whites of the base skin under each iris.
    let rgb = |buf: &[u8], p: usize| [buf[4 * p], buf[4 * p + 1], buf[4 * p + 2]];
    let lab: Vec<Lab> = (0..n)
        .map(|p| srgb8_to_lab(rgb(layers.base_skin, p)))
        .collect();
    let skin = skin_mode(&lab, &|p| face.bits[p])
        .ok_or_else(|| Error::internal("a face region without pixels"))?;
    let marks = skin_marks(&lab, &face, skin);
    let mark_comps = marks.components(true);
    let mut owner = vec![usize::MAX; n];
    for (k, c) in mark_comps.iter().enumerate() {
        for &p in &c.pixels {
            owner[p] = k;
        }
    }
    let lash_comps =
        Mask::from_fn(w, h, |p| layers.brow_lash[4 * p + 3] >= OPAQUE_ALPHA).components(true);
    let mut used: Vec<Option<usize>> = vec![None; mark_comps.len()];
    let mut shapes = Vec::new();
    for (e, iris) in irises.iter().enumerate() {
        let side = if e == 1 { "image-right" } else { "image-left" };
        let mut sclera = Mask::new(w, h);
        for &p in &iris.pixels {
            let k = owner[p];
            if k == usize::MAX {
                continue;
            }
            if used[k].is_some_and(|o| o != e) {
                return Err(Error::invalid(format!(
                    "face layer base_skin: one eye-white region is under both irises (around ({:.0}, \
                     {:.0}) and ({:.0}, {:.0})); each eye needs its own",
                    irises[0].centroid[0],
                    irises[0].centroid[1],
                    irises[1].centroid[0],
                    irises[1].centroid[1]
                )));
            }
            if used[k].is_none() {
                used[k] = Some(e);
                for &q in &mark_comps[k].pixels {
                    sclera.bits[q] = true;
                }
            }
        }
        if sclera.count() == 0 {
            return Err(Error::invalid(format!(
                "face layer base_skin: no eye white under the {side} iris (around ({:.0}, {:.0})): the base \
                 skin must show the eye white (a colour away from the skin's) under each iris",
                iris.centroid[0], iris.centroid[1]
            )));
        }
        let mut opening = sclera.clone();
        let mut lash = Mask::new(w, h);
        for c in &lash_comps {
            let touches = c.pixels.iter().any(|&p| {
                let (x, y) = (xy(p).0 as i64, xy(p).1 as i64);
                (-1..=1).any(|dy| (-1..=1).any(|dx| sclera.at(x + dx, y + dy)))
            });
            if touches {
                for &p in &c.pixels {
                    lash.bits[p] = true;
                    opening.bits[p] = true;
                }
            }
        }
        let region = opening.filled();
        let visible: Vec<usize> = (0..n)
            .filter(|&p| iris_opaque.bits[p] && region.bits[p] && !lash.bits[p])
            .collect();
        if visible.is_empty() {
            return Err(Error::invalid(format!(
                "face layer iris: the {side} iris (around ({:.0}, {:.0})) is all outside its eye opening \
                 or under the lash line",
                iris.centroid[0], iris.centroid[1]
            )));
        }
        let bbox = region.components(true);
        let (bw, bh) = bbox
            .first()
            .map_or((w as f32, h as f32), |c| (c.w() as f32, c.h() as f32));
        shapes.push(EyeShape {
            ellipse: fit_iris(&visible, &region, &lash, bw, bh),
            centroid: centroid(&region),
            region,
            image_right: e == 1,
        });
    }
    let gaze = gaze_contract(&shapes, layers.iris, w, h, input.projection);
    let mut eye_mask = vec![0u8; n];
    for s in &shapes {
        for (m, &b) in eye_mask.iter_mut().zip(&s.region.bits) {
            if b {
                *m = 255;
            }
        }
    }
    let mut base_skin = layers.base_skin.to_vec();
    for p in (0..n).filter(|&p| !face.bits[p]) {
        base_skin[4 * p + 3] = 0;
    }
    Ok(FaceLayers {
        width: input.width,
        height: input.height,
        base_skin,
        iris: layers.iris.to_vec(),
        brow_lash: layers.brow_lash.to_vec(),
        eye_mask,
        gaze,
    })
}
