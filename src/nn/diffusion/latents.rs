//! Files of the VAE's command line: images in and out as the diffusers pipelines convert them
//! (`[0, 255]` -> `x / 255 * 2 - 1`; decoded `clamp(x / 2 + 0.5, 0, 1) * 255`, rounded) and latents as a
//! safetensors file with one `latents` tensor `[n, C, h, w]` (float32, already multiplied by the
//! scaling factor, which the metadata records).

use crate::error::{Error, Result};
use crate::io::write_atomic;
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Name of the tensor in a latents file.
pub const LATENTS_KEY: &str = "latents";

/// Decodes a PNG or JPEG into `[1, 3, H, W]` in [-1, 1] (alpha composited on white, as the project's
/// input views are). `multiple` is the size both sides must be a multiple of (the VAE's downscale).
pub fn read_image(path: &Path, multiple: usize) -> Result<(Vec<f32>, [usize; 4])> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path.display(), e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path.display(), e))?
        .decode()
        .map_err(|e| Error::format(format!("{}: cannot decode image: {e}", path.display())))?
        .to_rgba8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 || w % multiple != 0 || h % multiple != 0 {
        return Err(Error::invalid(format!(
            "{}: image is {w}x{h}; the VAE needs both sides positive multiples of {multiple}",
            path.display()
        )));
    }
    let mut out = vec![0f32; 3 * w * h];
    for (i, px) in img.as_raw().chunks_exact(4).enumerate() {
        let a = f32::from(px[3]) / 255.0;
        for c in 0..3 {
            let v = f32::from(px[c]) / 255.0 * a + (1.0 - a);
            out[c * w * h + i] = v * 2.0 - 1.0;
        }
    }
    Ok((out, [1, 3, h, w]))
}

/// Writes decoded images `[n, 3, H, W]` (about [-1, 1]) as PNG: `path` itself for one image, else
/// `<stem>-<i>.png` beside it. Returns the paths written. Nothing is written if any image fails.
pub fn write_images(path: &Path, data: &[f32], [n, c, h, w]: [usize; 4]) -> Result<Vec<PathBuf>> {
    if c != 3 || data.len() != n * c * h * w || n == 0 {
        return Err(Error::invalid(format!(
            "images [{n}, {c}, {h}, {w}] with {} values: want RGB",
            data.len()
        )));
    }
    let mut files = Vec::new();
    for (i, img) in data.chunks_exact(3 * h * w).enumerate() {
        let mut rgb = vec![0u8; 3 * h * w];
        for p in 0..h * w {
            for ch in 0..3 {
                let v = (img[ch * h * w + p] / 2.0 + 0.5).clamp(0.0, 1.0);
                rgb[3 * p + ch] = (v * 255.0).round() as u8;
            }
        }
        let buf = image::RgbImage::from_raw(w as u32, h as u32, rgb)
            .ok_or_else(|| Error::internal(format!("image buffer for {w}x{h}")))?;
        let mut png = Vec::new();
        buf.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| Error::internal(format!("PNG encoding of {w}x{h}: {e}")))?;
        let target = if n == 1 {
            path.to_path_buf()
        } else {
            let stem = path.file_stem().unwrap_or_default().to_string_lossy();
            path.with_file_name(format!("{stem}-{i}.png"))
        };
        files.push((target, png));
    }
    for (p, png) in &files {
        write_atomic(p, png)?;
    }
    Ok(files.into_iter().map(|f| f.0).collect())
}

/// Writes `latents [n, C, h, w]` with `scaling_factor` in the metadata.
pub fn write_latents(
    path: &Path,
    latents: &[f32],
    shape: [usize; 4],
    scaling_factor: f32,
) -> Result<()> {
    if latents.len() != shape.iter().product::<usize>() {
        return Err(Error::internal(format!(
            "latents {shape:?} with {} values",
            latents.len()
        )));
    }
    let view = TensorView::new(Dtype::F32, shape.to_vec(), bytemuck::cast_slice(latents))
        .map_err(|e| Error::internal(format!("latents {shape:?}: {e}")))?;
    let meta = HashMap::from([("scaling_factor".to_string(), scaling_factor.to_string())]);
    let bytes = safetensors::serialize([(LATENTS_KEY, view)], Some(meta))
        .map_err(|e| Error::internal(format!("latents {shape:?}: {e}")))?;
    write_atomic(path, &bytes)
}

/// Reads the `latents` tensor of a safetensors file: float32 `[n, C, h, w]`.
pub fn read_latents(path: &Path) -> Result<(Vec<f32>, [usize; 4])> {
    let shown = path.display();
    let bytes = std::fs::read(path).map_err(|e| Error::io(&shown, e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::format(format!("{shown}: not a valid safetensors file: {e}")))?;
    let t = st.tensor(LATENTS_KEY).map_err(|_| {
        Error::invalid(format!(
            "{shown}: no tensor '{LATENTS_KEY}' (found: {})",
            st.names().join(", ")
        ))
    })?;
    let shape: [usize; 4] = t.shape().try_into().map_err(|_| {
        Error::invalid(format!(
            "{shown}: {LATENTS_KEY} has shape {:?}; want [n, channels, h, w]",
            t.shape()
        ))
    })?;
    if t.dtype() != Dtype::F32 {
        return Err(Error::invalid(format!(
            "{shown}: {LATENTS_KEY} is {:?}; want F32",
            t.dtype()
        )));
    }
    let data = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((data, shape))
}
