//! One picture in, six S-LRM input views out: the StdGEN front end (canonicalization, then multi-view
//! generation) with the original inference scripts' image handling.
//!
//! - Canonicalization input (`infer_canonicalize.py` `process_image`): crop to the alpha's bounding box
//!   (PIL's exclusive right/bottom edge, so the last row and column of the box are dropped as there),
//!   centre it on a transparent canvas 1.2x its larger side with the output's aspect ratio, bicubic resize
//!   to the model size (Pillow resamples RGBA premultiplied), composite on white.
//! - Multi-view input (`infer_multiview.py` `load_rgb` + its transforms): the image scaled to the canvas
//!   height keeping its aspect, centred on a white square of side `max(H, W)`, centre-cropped to `H x W`,
//!   mapped to [-1, 1]. (The original pastes on a fixed 1024 canvas and resizes to `max(H, W)`; at the
//!   released 1024 these are the same.)
//! - S-LRM input (`infer_slrm.py`): level 0's six colour views resized to the model's input size
//!   (antialiased bicubic). The original goes through 8-bit PNGs stretched to 1024x1024 with Lanczos first;
//!   here the float views are resized directly.
//!
//! Resizes use [`resize_bicubic_aa`] (the a = -0.5 antialiased bicubic Pillow and torchvision share).

use crate::error::{Error, Result};
use crate::nn::diffusion::multiview::LevelOutput;
use crate::nn::diffusion::noise::GaussianNoise;
use crate::nn::diffusion::{CanonicalizePipeline, Draws, MultiviewPipeline, SamplerOptions};
use crate::nn::image::{composite_on_white, resize_bicubic_aa, PixelFormat, PixelView};
use std::path::Path;

/// The canonicalization pipeline's released image size (height, width).
pub const CANONICALIZE_SIZE: [usize; 2] = [1024, 640];
/// The multi-view pipeline's released image size (height, width).
pub const MULTIVIEW_SIZE: [usize; 2] = [1024, 576];
/// Largest image side a caller may ask the diffusion pipelines for.
pub const MAX_SIDE: usize = 4096;

/// Checks a requested pipeline image size against the pipeline's multiple, naming it.
pub fn check_size(what: &str, [h, w]: [usize; 2], multiple: usize) -> Result<()> {
    if h == 0 || w == 0 || h > MAX_SIDE || w > MAX_SIDE || h % multiple != 0 || w % multiple != 0 {
        return Err(Error::invalid(format!(
            "{what} size {h}x{w}: each side must be a positive multiple of {multiple} up to {MAX_SIDE}"
        )));
    }
    Ok(())
}

/// `process_image`: the picture as the canonicalization pipeline's input `[3, h, w]` in [0, 1].
pub fn canonicalize_input(view: &PixelView<'_>, [h, w]: [usize; 2]) -> Result<Vec<f32>> {
    view.validate()?;
    let (pw, ph) = (view.width, view.height);
    let bpp = view.format.bytes_per_pixel();
    let alpha = |x: usize, y: usize| -> u8 {
        match view.format {
            PixelFormat::Rgba8 => view.data[y * view.stride + x * bpp + 3],
            PixelFormat::Rgb8 => 255,
        }
    };
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..ph {
        for x in 0..pw {
            if alpha(x, y) != 0 {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if x0 == usize::MAX {
        return Err(Error::invalid(format!(
            "picture {pw}x{ph} is fully transparent: nothing to canonicalize"
        )));
    }
    // PIL's crop box is exclusive at (max_x, max_y); keep at least one pixel.
    let (cw, ch) = ((x1 - x0).max(1), (y1 - y0).max(1));
    let max_dim = cw.max(ch) as f64;
    let canvas_h = (max_dim * 1.2) as usize;
    let canvas_w = (max_dim / (h as f64 / w as f64) * 1.2) as usize;
    let (canvas_h, canvas_w) = (canvas_h.max(1), canvas_w.max(1));
    let left = (canvas_w as i64 - cw as i64).div_euclid(2);
    let top = (canvas_h as i64 - ch as i64).div_euclid(2);
    // Premultiplied RGBA planes of the canvas (transparent black outside the pasted crop).
    let mut planes = vec![0f32; 4 * canvas_h * canvas_w];
    for y in 0..ch {
        for x in 0..cw {
            let (cx, cy) = (x as i64 + left, y as i64 + top);
            if cx < 0 || cy < 0 || cx >= canvas_w as i64 || cy >= canvas_h as i64 {
                continue;
            }
            let (sx, sy) = (x0 + x, y0 + y);
            let px = &view.data[sy * view.stride + sx * bpp..];
            let a = f32::from(alpha(sx, sy)) / 255.0;
            let at = cy as usize * canvas_w + cx as usize;
            for c in 0..3 {
                planes[c * canvas_h * canvas_w + at] = f32::from(px[c]) / 255.0 * a;
            }
            planes[3 * canvas_h * canvas_w + at] = a;
        }
    }
    let r = resize_bicubic_aa(&planes, 4, canvas_h, canvas_w, h, w)?;
    let n = h * w;
    let mut out = vec![0f32; 3 * n];
    for i in 0..n {
        let a = r[3 * n + i].clamp(0.0, 1.0);
        for c in 0..3 {
            out[c * n + i] = (r[c * n + i].clamp(0.0, 1.0) + (1.0 - a)).clamp(0.0, 1.0);
        }
    }
    Ok(out)
}

/// `load_rgb` + CenterCrop: an RGB image `[3, h0, w0]` in [0, 1] as the multi-view pipeline's input
/// `[3, h, w]` in [-1, 1].
pub fn multiview_input(rgb: &[f32], [h0, w0]: [usize; 2], [h, w]: [usize; 2]) -> Result<Vec<f32>> {
    if h0 == 0 || w0 == 0 || rgb.len() != 3 * h0 * w0 {
        return Err(Error::invalid(format!(
            "multi-view input: {} values for a 3x{h0}x{w0} image",
            rgb.len()
        )));
    }
    let s = h.max(w);
    let new_w = ((w0 as f64 / h0 as f64) * s as f64) as usize;
    let new_w = new_w.max(1);
    let scaled = resize_bicubic_aa(rgb, 3, h0, w0, s, new_w)?;
    let offset = (s as i64 - new_w as i64).div_euclid(2);
    let top = ((s - h) as f64 / 2.0).round() as usize;
    let left = ((s - w) as f64 / 2.0).round() as i64;
    let mut out = vec![1.0f32; 3 * h * w];
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                // Canvas column of this output pixel, then the scaled image's column there.
                let sx = x as i64 + left - offset;
                if sx >= 0 && (sx as usize) < new_w {
                    let v = scaled[(c * s + y + top) * new_w + sx as usize];
                    out[(c * h + y) * w + x] = v.clamp(0.0, 1.0);
                }
            }
        }
    }
    for v in &mut out {
        *v = *v * 2.0 - 1.0;
    }
    Ok(out)
}

/// Level 0's colour views (`rows` `[2 * views, 3, H, W]`, normal views first) as the S-LRM's input views
/// `[views, 3, size, size]` in [0, 1].
pub fn slrm_views(
    images: &[f32],
    views: usize,
    [h, w]: [usize; 2],
    size: usize,
) -> Result<Vec<f32>> {
    let per = 3 * h * w;
    if images.len() != 2 * views * per {
        return Err(Error::invalid(format!(
            "multi-view images: {} values, expected [{}, 3, {h}, {w}]",
            images.len(),
            2 * views
        )));
    }
    let mut out = Vec::with_capacity(views * 3 * size * size);
    for v in 0..views {
        let colour = &images[(views + v) * per..(views + v + 1) * per];
        let r = resize_bicubic_aa(colour, 3, h, w, size, size)?;
        out.extend(r.into_iter().map(|x| x.clamp(0.0, 1.0)));
    }
    Ok(out)
}

/// Writes an RGB image `[3, h, w]` in [0, 1] as an 8-bit PNG (atomically).
pub fn write_png(path: &Path, rgb: &[f32], [h, w]: [usize; 2]) -> Result<()> {
    if rgb.len() != 3 * h * w {
        return Err(Error::internal(format!(
            "PNG {}: {} values for 3x{h}x{w}",
            path.display(),
            rgb.len()
        )));
    }
    let mut px = vec![0u8; 3 * h * w];
    for i in 0..h * w {
        for c in 0..3 {
            px[3 * i + c] = (rgb[c * h * w + i].clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    }
    let img = image::RgbImage::from_raw(w as u32, h as u32, px)
        .ok_or_else(|| Error::internal(format!("image buffer for {w}x{h}")))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| Error::internal(format!("PNG encoding of {w}x{h}: {e}")))?;
    crate::io::write_atomic(path, &png)
}

/// Writes a level's views as the original does: `DIR/level{L}/normal_{j}.png` and `color_{j}.png`.
pub fn write_level(dir: &Path, level: &LevelOutput, views: usize, size: [usize; 2]) -> Result<()> {
    let d = dir.join(format!("level{}", level.level));
    std::fs::create_dir_all(&d).map_err(|e| Error::io(d.display(), e))?;
    let per = 3 * size[0] * size[1];
    for j in 0..views {
        write_png(
            &d.join(format!("normal_{j}.png")),
            &level.images[j * per..(j + 1) * per],
            size,
        )?;
        write_png(
            &d.join(format!("color_{j}.png")),
            &level.images[(views + j) * per..(views + j + 1) * per],
            size,
        )?;
    }
    Ok(())
}

/// The picture front end's options.
#[derive(Debug, Clone)]
pub struct PictureOptions {
    /// Canonicalization sampler settings.
    pub canonicalize: SamplerOptions,
    /// Multi-view sampler settings.
    pub multiview: SamplerOptions,
    /// Seed of both pipelines' noise (the multi-view stream is derived from it).
    pub seed: u64,
    /// Canonicalization image size (height, width).
    pub canonicalize_size: [usize; 2],
    /// Multi-view image size (height, width).
    pub multiview_size: [usize; 2],
}

/// What the front end produced before the S-LRM.
pub struct PictureStages {
    /// The A-pose image `[3, h, w]` in [0, 1]: the canonicalization output at the canonicalization size,
    /// or, when canonicalization was skipped, the picture itself composited on white at its own size.
    pub apose: Vec<f32>,
    /// Its size (height, width).
    pub apose_size: [usize; 2],
    /// Level 0's views `[12, 3, H, W]` in [0, 1] (normal views, then colour views).
    pub views: Vec<f32>,
    /// Their size (height, width).
    pub views_size: [usize; 2],
}

/// The seed of the multi-view pipeline's noise stream for a run seeded with `seed`.
pub fn multiview_seed(seed: u64) -> u64 {
    seed ^ 0x9E37_79B9_7F4A_7C15
}

/// Runs canonicalization on `picture` (progress stage 0). Returns the A-pose image and its size.
pub fn canonicalize_only(
    c: &CanonicalizePipeline,
    picture: &PixelView<'_>,
    opts: &PictureOptions,
    progress: &mut dyn FnMut(usize, usize, usize) -> bool,
) -> Result<(Vec<f32>, [usize; 2])> {
    check_size(
        "canonicalization",
        opts.canonicalize_size,
        c.size_multiple(),
    )?;
    let [h, w] = opts.canonicalize_size;
    let input = canonicalize_input(picture, opts.canonicalize_size)?;
    let mut draws = Draws::Seeded(GaussianNoise::new(opts.seed));
    let out = c.run(
        &input,
        [1, 3, h, w],
        &opts.canonicalize,
        &mut draws,
        &mut |d, t| progress(0, d, t),
        None,
    )?;
    Ok((out, opts.canonicalize_size))
}

/// Runs the multi-view pipeline (level 0; progress stage 1) on the A-pose image `apose` (from
/// [`canonicalize_only`]) or, when `None`, on `picture` itself composited on white.
pub fn multiview_only(
    multiview: &MultiviewPipeline,
    apose: Option<(Vec<f32>, [usize; 2])>,
    picture: &PixelView<'_>,
    opts: &PictureOptions,
    progress: &mut dyn FnMut(usize, usize, usize) -> bool,
) -> Result<PictureStages> {
    check_size("multi-view", opts.multiview_size, multiview.size_multiple())?;
    let (apose, apose_size) = match apose {
        Some(a) => a,
        None => {
            picture.validate()?;
            (
                composite_on_white(picture)?,
                [picture.height, picture.width],
            )
        }
    };
    let [h, w] = opts.multiview_size;
    let mv_in = multiview_input(&apose, apose_size, opts.multiview_size)?;
    let mut draws = Draws::Seeded(GaussianNoise::new(multiview_seed(opts.seed)));
    let mut levels = multiview.run(
        &mv_in,
        [1, 3, h, w],
        None,
        &[0],
        &opts.multiview,
        &mut draws,
        &mut |d, t| progress(1, d, t),
        None,
    )?;
    let level0 = levels
        .pop()
        .ok_or_else(|| Error::internal("the multi-view pipeline returned no level"))?;
    Ok(PictureStages {
        apose,
        apose_size,
        views: level0.images,
        views_size: opts.multiview_size,
    })
}

/// Both pipelines on `picture` (canonicalization unless `canonicalize` is `None`, i.e. the picture is
/// already an A-pose front image), then the multi-view pipeline's level 0. `progress(stage, done, total)`
/// reports every denoising step (stage 0 canonicalization, 1 multi-view); returning false cancels.
pub fn picture_to_views(
    canonicalize: Option<&CanonicalizePipeline>,
    multiview: &MultiviewPipeline,
    picture: &PixelView<'_>,
    opts: &PictureOptions,
    progress: &mut dyn FnMut(usize, usize, usize) -> bool,
) -> Result<PictureStages> {
    check_size("multi-view", opts.multiview_size, multiview.size_multiple())?;
    let apose = match canonicalize {
        Some(c) => Some(canonicalize_only(c, picture, opts, progress)?),
        None => None,
    };
    multiview_only(multiview, apose, picture, opts, progress)
}
