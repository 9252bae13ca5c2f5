//! The CLIP image preprocessing of both diffusion pipelines, on the host (a 224x224 image op, a few
//! million multiply-adds):
//! - multi-view (`CLIP_preprocess` of the original): an image in [-1, 1] -> `F.interpolate(bicubic,
//!   A = -0.75, align_corners=True)` without antialiasing (kornia's `resize`) -> `(x + 1) / 2` ->
//!   `(x - mean) / std`;
//! - canonicalisation: an image in [0, 1] -> torchvision's `TF.resize(BICUBIC)` (antialiased, A = -0.5,
//!   [`resize_bicubic_aa`]) -> `(x - mean) / std`.
//!
//! Both in f32 in torch's order of operations: the align-corners resize weighs 4 rows of 4-tap horizontal
//! sums, as `upsample_bicubic2d`'s CPU kernel does.

use crate::error::{Error, Result};
use crate::nn::image::resize_bicubic_aa;

/// `CLIPImageProcessor`'s (OpenAI CLIP's) per-channel mean.
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
/// `CLIPImageProcessor`'s (OpenAI CLIP's) per-channel standard deviation.
// The digits as published (torch rounds the same decimal to f32).
#[allow(clippy::excessive_precision)]
pub const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_58, 0.275_777_11];

/// torch's bicubic coefficient (`upsample_bicubic2d`).
const A: f32 = -0.75;

fn cubic1(x: f32) -> f32 {
    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
}

fn cubic2(x: f32) -> f32 {
    ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A
}

/// Source indices (clamped) and weights of output `i` along an axis of `inp` -> `out` with
/// align_corners=True, as `compute_indices_weights_cubic` computes them in f32.
fn taps(i: usize, inp: usize, out: usize) -> ([usize; 4], [f32; 4]) {
    let scale = if out > 1 {
        (inp - 1) as f32 / (out - 1) as f32
    } else {
        0.0
    };
    let real = scale * i as f32;
    let idx = real.floor();
    let t = (real - idx).clamp(0.0, 1.0);
    let w = [cubic2(t + 1.0), cubic1(t), cubic1(1.0 - t), cubic2(2.0 - t)];
    let last = inp as i64 - 1;
    let ids = [0i64, 1, 2, 3].map(|j| (idx as i64 - 1 + j).clamp(0, last) as usize);
    (ids, w)
}

/// Resizes planar `[planes, h, w]` to `[planes, out_h, out_w]` like `F.interpolate(mode="bicubic",
/// align_corners=True)` without antialiasing (border taps clamped).
pub fn resize_bicubic_align_corners(
    src: &[f32],
    planes: usize,
    [h, w]: [usize; 2],
    [out_h, out_w]: [usize; 2],
) -> Result<Vec<f32>> {
    if h == 0 || w == 0 || out_h == 0 || out_w == 0 {
        return Err(Error::invalid(format!(
            "resize: zero size ({w}x{h} -> {out_w}x{out_h})"
        )));
    }
    if src.len() != planes * h * w {
        return Err(Error::invalid(format!(
            "resize: {} values for {planes} x {h} x {w}",
            src.len()
        )));
    }
    let xt: Vec<_> = (0..out_w).map(|x| taps(x, w, out_w)).collect();
    let yt: Vec<_> = (0..out_h).map(|y| taps(y, h, out_h)).collect();
    let mut out = vec![0f32; planes * out_h * out_w];
    for (p, plane) in src.chunks_exact(h * w).enumerate() {
        for (y, (yi, yw)) in yt.iter().enumerate() {
            for (x, (xi, xw)) in xt.iter().enumerate() {
                let row = |r: usize| {
                    let s = &plane[r * w..(r + 1) * w];
                    let mut acc = s[xi[0]] * xw[0];
                    for j in 1..4 {
                        acc += s[xi[j]] * xw[j];
                    }
                    acc
                };
                let mut acc = row(yi[0]) * yw[0];
                for j in 1..4 {
                    acc += row(yi[j]) * yw[j];
                }
                out[(p * out_h + y) * out_w + x] = acc;
            }
        }
    }
    Ok(out)
}

fn check_rgb(what: &str, img: &[f32], [n, c, h, w]: [usize; 4]) -> Result<()> {
    if c != 3 || n == 0 || img.len() != n * c * h * w {
        return Err(Error::invalid(format!(
            "{what}: {} values for an image batch [{n}, {c}, {h}, {w}]; expected [n >= 1, 3, h, w]",
            img.len()
        )));
    }
    if let Some(i) = img.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(format!(
            "{what}: pixel value {} at index {i} is not finite",
            img[i]
        )));
    }
    Ok(())
}

fn normalise(x: &mut [f32], size: usize) {
    for (i, v) in x.iter_mut().enumerate() {
        let c = (i / (size * size)) % 3;
        *v = (*v - CLIP_MEAN[c]) / CLIP_STD[c];
    }
}

/// The multi-view pipeline's `CLIP_preprocess`: `img [n, 3, h, w]` in [-1, 1] -> `[n, 3, size, size]`.
pub fn clip_preprocess_multiview(img: &[f32], shape: [usize; 4], size: usize) -> Result<Vec<f32>> {
    check_rgb("CLIP preprocess", img, shape)?;
    let [n, c, h, w] = shape;
    let mut x = resize_bicubic_align_corners(img, n * c, [h, w], [size, size])?;
    for v in x.iter_mut() {
        *v = (*v + 1.0) / 2.0;
    }
    normalise(&mut x, size);
    Ok(x)
}

/// The canonicalisation pipeline's CLIP input: `img [n, 3, h, w]` in [0, 1] -> torchvision's antialiased
/// bicubic resize -> `[n, 3, size, size]` normalised.
pub fn clip_preprocess_canonicalize(
    img: &[f32],
    shape: [usize; 4],
    size: usize,
) -> Result<Vec<f32>> {
    check_rgb("CLIP preprocess", img, shape)?;
    let [n, c, h, w] = shape;
    let mut x = resize_bicubic_aa(img, n * c, h, w, size, size)?;
    normalise(&mut x, size);
    Ok(x)
}
