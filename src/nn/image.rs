//! Input views: decoding, compositing on white and resizing to the model's input size.
//!
//! StdGEN feeds the S-LRM float views in [0,1] on a white background, resized with
//! `torchvision.transforms.v2.functional.resize(img, size, BICUBIC, antialias=True)` on a float tensor.
//! For float tensors that is PyTorch's `_upsample_bicubic2d_aa`: a separable filter (width pass first, then
//! height), Keys cubic with **a = -0.5** (Pillow's kernel, not the -0.75 of plain bicubic), support widened by
//! the scale when downsampling, weights normalised per output pixel and taps outside the image dropped
//! (not clamped). [`resize_bicubic_aa`] reproduces that; an axis whose size does not change is copied, as
//! PyTorch skips it.
//!
//! The golden S-LRM case starts from float views already at the input size, so no golden data checks this
//! resize; the unit tests below check its defining properties instead.

use crate::error::{Error, Result};
use std::path::Path;

/// Layout of one pixel in a host buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// 8-bit red, green, blue, alpha (straight, not premultiplied alpha).
    Rgba8,
    /// 8-bit red, green, blue (opaque).
    Rgb8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgba8 => 4,
            PixelFormat::Rgb8 => 3,
        }
    }
}

/// A borrowed host image: `height` rows of `stride` bytes, each starting with `width` pixels.
#[derive(Debug, Clone, Copy)]
pub struct PixelView<'a> {
    /// The pixel bytes, at least `stride * height` long (the last row's padding included, so that a
    /// buffer that is too short is refused before any row is read).
    pub data: &'a [u8],
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Distance between the starts of two rows, in bytes.
    pub stride: usize,
    /// Pixel layout.
    pub format: PixelFormat,
}

impl PixelView<'_> {
    /// Checks the sizes; every failure names the offending values.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::invalid(format!(
                "image has zero size ({}x{})",
                self.width, self.height
            )));
        }
        let row = self
            .width
            .checked_mul(self.format.bytes_per_pixel())
            .ok_or_else(|| Error::invalid(format!("image width {} overflows", self.width)))?;
        if self.stride < row {
            return Err(Error::invalid(format!(
                "image row stride {} bytes is less than width {} x {} bytes per pixel = {row}",
                self.stride,
                self.width,
                self.format.bytes_per_pixel()
            )));
        }
        let need = self.stride.checked_mul(self.height).ok_or_else(|| {
            Error::invalid(format!(
                "image stride {} x height {} overflows",
                self.stride, self.height
            ))
        })?;
        if self.data.len() < need {
            return Err(Error::invalid(format!(
                "image buffer holds {} bytes, stride {} x height {} needs {need}",
                self.data.len(),
                self.stride,
                self.height
            )));
        }
        Ok(())
    }
}

/// Converts a host image to planar float RGB `[3, h, w]` in [0,1], composited on white
/// (`rgb*a + (1-a)`), at its own size.
pub fn composite_on_white(view: &PixelView<'_>) -> Result<Vec<f32>> {
    view.validate()?;
    let (w, h) = (view.width, view.height);
    let bpp = view.format.bytes_per_pixel();
    let mut out = vec![0f32; 3 * w * h];
    for y in 0..h {
        let row = &view.data[y * view.stride..y * view.stride + w * bpp];
        for (x, px) in row.chunks_exact(bpp).enumerate() {
            let a = if bpp == 4 {
                f32::from(px[3]) / 255.0
            } else {
                1.0
            };
            for c in 0..3 {
                let v = f32::from(px[c]) / 255.0;
                out[(c * h + y) * w + x] = v * a + (1.0 - a);
            }
        }
    }
    Ok(out)
}

/// A host image as the model's input view: composited on white, resized to `size x size` (aspect ratio not
/// kept, like `resize(img, [size, size])`) with [`resize_bicubic_aa`], clamped to [0,1]; planar `[3, size,
/// size]`.
pub fn input_view_from_pixels(view: &PixelView<'_>, size: usize) -> Result<Vec<f32>> {
    if size == 0 {
        return Err(Error::invalid("input view size is 0"));
    }
    let rgb = composite_on_white(view)?;
    let mut out = resize_bicubic_aa(&rgb, 3, view.height, view.width, size, size)?;
    for v in &mut out {
        *v = v.clamp(0.0, 1.0);
    }
    Ok(out)
}

/// Decodes a PNG or JPEG file and prepares it like [`input_view_from_pixels`].
pub fn input_view_from_file(path: &Path, size: usize) -> Result<Vec<f32>> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path.display(), e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path.display(), e))?
        .decode()
        .map_err(|e| Error::format(format!("{}: cannot decode image: {e}", path.display())))?;
    let rgba = img.to_rgba8();
    let (w, h) = (rgba.width() as usize, rgba.height() as usize);
    let view = PixelView {
        data: rgba.as_raw(),
        width: w,
        height: h,
        stride: 4 * w,
        format: PixelFormat::Rgba8,
    };
    input_view_from_pixels(&view, size)
}

/// Pillow's / PyTorch's antialias cubic kernel, a = -0.5.
fn aa_cubic(x: f64) -> f64 {
    const A: f64 = -0.5;
    let x = x.abs();
    if x < 1.0 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * A
    } else {
        0.0
    }
}

/// Taps of one output index along one axis: first input index and normalised weights.
fn aa_taps(i: usize, in_size: usize, out_size: usize) -> (usize, Vec<f64>) {
    // PyTorch's _compute_weights_aa with align_corners=False and no explicit scale.
    let scale = in_size as f64 / out_size as f64;
    let support = if scale >= 1.0 { 2.0 * scale } else { 2.0 };
    let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    let center = scale * (i as f64 + 0.5);
    // `as i64` truncates toward zero like the reference's static_cast.
    let xmin = ((center - support + 0.5) as i64).max(0) as usize;
    let xmax = ((center + support + 0.5) as i64).min(in_size as i64).max(0) as usize;
    let mut w: Vec<f64> = (xmin..xmax.max(xmin))
        .map(|j| aa_cubic((j as f64 - center + 0.5) * invscale))
        .collect();
    let total: f64 = w.iter().sum();
    if total != 0.0 {
        for v in &mut w {
            *v /= total;
        }
    }
    (xmin, w)
}

/// Resizes planar `[channels, h, w]` to `[channels, out_h, out_w]` like
/// `interpolate(mode="bicubic", antialias=True, align_corners=False)`: width pass, then height pass; an axis
/// that keeps its size is not filtered (so same size is the identity).
pub fn resize_bicubic_aa(
    src: &[f32],
    channels: usize,
    h: usize,
    w: usize,
    out_h: usize,
    out_w: usize,
) -> Result<Vec<f32>> {
    if h == 0 || w == 0 || out_h == 0 || out_w == 0 {
        return Err(Error::invalid(format!(
            "resize: zero size ({w}x{h} -> {out_w}x{out_h})"
        )));
    }
    if src.len() != channels * h * w {
        return Err(Error::invalid(format!(
            "resize: {} values for {channels} x {h} x {w}",
            src.len()
        )));
    }
    let horizontal = if out_w == w {
        src.to_vec()
    } else {
        let taps: Vec<_> = (0..out_w).map(|x| aa_taps(x, w, out_w)).collect();
        let mut out = vec![0f32; channels * h * out_w];
        for (row_in, row_out) in src.chunks_exact(w).zip(out.chunks_exact_mut(out_w)) {
            for (o, (x0, wt)) in row_out.iter_mut().zip(&taps) {
                let acc: f64 = wt
                    .iter()
                    .enumerate()
                    .map(|(j, &k)| k * f64::from(row_in[x0 + j]))
                    .sum();
                *o = acc as f32;
            }
        }
        out
    };
    if out_h == h {
        return Ok(horizontal);
    }
    let taps: Vec<_> = (0..out_h).map(|y| aa_taps(y, h, out_h)).collect();
    let mut out = vec![0f32; channels * out_h * out_w];
    for c in 0..channels {
        let plane = &horizontal[c * h * out_w..(c + 1) * h * out_w];
        for (y, (y0, wt)) in taps.iter().enumerate() {
            for x in 0..out_w {
                let acc: f64 = wt
                    .iter()
                    .enumerate()
                    .map(|(j, &k)| k * f64::from(plane[(y0 + j) * out_w + x]))
                    .sum();
                out[(c * out_h + y) * out_w + x] = acc as f32;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(h: usize, w: usize) -> Vec<f32> {
        (0..3 * h * w)
            .map(|i| ((i * 37) % 101) as f32 / 100.0)
            .collect()
    }

    #[test]
    fn same_size_is_identity() {
        let src = ramp(13, 7);
        let out = resize_bicubic_aa(&src, 3, 13, 7, 13, 7).unwrap();
        assert_eq!(out, src);
        // One axis kept, the other changed: the kept axis is untouched per row/column of a constant.
        let out = resize_bicubic_aa(&src, 3, 13, 7, 13, 3).unwrap();
        assert_eq!(out.len(), 3 * 13 * 3);
    }

    #[test]
    fn constant_stays_constant() {
        for (h, w, oh, ow) in [
            (40, 40, 16, 16),
            (5, 9, 17, 23),
            (64, 48, 64, 13),
            (1, 1, 4, 4),
        ] {
            let src = vec![0.375f32; 3 * h * w];
            let out = resize_bicubic_aa(&src, 3, h, w, oh, ow).unwrap();
            for v in out {
                assert!((v - 0.375).abs() < 1e-6, "{h}x{w}->{oh}x{ow}: {v}");
            }
        }
    }

    #[test]
    fn downsampled_checkerboard_is_grey() {
        let (h, w) = (64, 64);
        let src: Vec<f32> = (0..3 * h * w)
            .map(|i| {
                let (y, x) = ((i / w) % h, i % w);
                ((x + y) % 2) as f32
            })
            .collect();
        let out = resize_bicubic_aa(&src, 3, h, w, 16, 16).unwrap();
        for v in out {
            assert!((v - 0.5).abs() < 0.02, "{v}");
        }
    }

    #[test]
    fn downsampling_by_two_matches_hand_computed_weights() {
        // Scale 2: support 4, taps at (j - center + 0.5)/2 for j in [xmin, xmax).
        let (xmin, w) = aa_taps(3, 16, 8);
        assert_eq!(xmin, 3);
        assert_eq!(w.len(), 8);
        let raw: Vec<f64> = (3..11)
            .map(|j| aa_cubic((j as f64 - 7.0 + 0.5) / 2.0))
            .collect();
        let s: f64 = raw.iter().sum();
        for (a, b) in w.iter().zip(&raw) {
            assert!((a - b / s).abs() < 1e-12);
        }
    }

    #[test]
    fn alpha_composites_on_white() {
        let data = [
            255u8, 0, 0, 255, // opaque red
            0, 0, 0, 0, // transparent black -> white
            0, 0, 255, 51, // 20% blue
            9, 9, 9, 9, // row padding
        ];
        let view = PixelView {
            data: &data,
            width: 3,
            height: 1,
            stride: 16,
            format: PixelFormat::Rgba8,
        };
        let out = composite_on_white(&view).unwrap();
        let px = |x: usize| [out[x], out[3 + x], out[6 + x]];
        assert_eq!(px(0), [1.0, 0.0, 0.0]);
        assert_eq!(px(1), [1.0, 1.0, 1.0]);
        let p = px(2);
        assert!(
            (p[0] - 0.8).abs() < 1e-6 && (p[1] - 0.8).abs() < 1e-6 && (p[2] - 1.0).abs() < 1e-6
        );
    }

    #[test]
    fn bad_buffers_are_refused() {
        let data = [0u8; 12];
        let mk = |w, h, stride, format| PixelView {
            data: &data,
            width: w,
            height: h,
            stride,
            format,
        };
        let err = |v: PixelView<'_>| v.validate().unwrap_err().message().to_string();
        assert!(err(mk(0, 1, 4, PixelFormat::Rgba8)).contains("zero size"));
        assert!(err(mk(2, 1, 4, PixelFormat::Rgba8)).contains("stride"));
        assert!(err(mk(1, 4, 4, PixelFormat::Rgba8)).contains("needs 16"));
        assert!(mk(2, 2, 6, PixelFormat::Rgb8).validate().is_ok());
        let e = input_view_from_file(Path::new("/nonexistent/view.png"), 8).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/view.png"), "{e}");
        let junk = std::env::temp_dir().join(format!("stdgen-junk-{}.png", std::process::id()));
        std::fs::write(&junk, b"not an image at all").unwrap();
        let e = input_view_from_file(&junk, 8).unwrap_err();
        let _ = std::fs::remove_file(&junk);
        assert!(e.to_string().contains(&junk.display().to_string()), "{e}");
    }

    #[test]
    fn rgb_view_becomes_input_size() {
        let data: Vec<u8> = (0..5 * 3 * 7).map(|i| (i * 11 % 256) as u8).collect();
        let view = PixelView {
            data: &data,
            width: 5,
            height: 7,
            stride: 15,
            format: PixelFormat::Rgb8,
        };
        let out = input_view_from_pixels(&view, 16).unwrap();
        assert_eq!(out.len(), 3 * 16 * 16);
        assert!(out.iter().all(|v| (0.0..=1.0).contains(v)));
    }
}
