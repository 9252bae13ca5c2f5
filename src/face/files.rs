//! Reading a front image and class map from PNG, and writing the face layers (PNG) and the gaze contract
//! (JSON) into a folder: all encoded first, then written, so an error leaves nothing behind.

use std::path::Path;

use super::decompose::FaceLayers;
use super::gaze::GazeContract;
use crate::{Error, Result};

/// A decoded image: RGBA8 straight alpha, row-major.
#[derive(Debug, Clone)]
pub struct Rgba8 {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `4 * width * height` bytes.
    pub pixels: Vec<u8>,
}

/// Reads an image file (PNG or JPEG) as RGBA8.
pub fn read_rgba8(path: &Path) -> Result<Rgba8> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path.display(), e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path.display(), e))?
        .decode()
        .map_err(|e| Error::format(format!("{}: {e}", path.display())))?
        .to_rgba8();
    Ok(Rgba8 {
        width: img.width(),
        height: img.height(),
        pixels: img.into_raw(),
    })
}

/// Reads a class map: an 8-bit grey PNG whose values are the classes (0 hair, 1 face skin, 2 body skin,
/// 3 cloth, others background); colour images are read by their red channel.
pub fn read_classes(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path.display(), e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path.display(), e))?
        .decode()
        .map_err(|e| Error::format(format!("{}: {e}", path.display())))?
        .to_luma8();
    Ok((img.width(), img.height(), img.into_raw()))
}

/// PNG bytes of an RGBA8 image.
pub fn png_rgba8(width: u32, height: u32, pixels: &[u8]) -> Result<Vec<u8>> {
    encode(width, height, pixels, image::ExtendedColorType::Rgba8)
}

/// PNG bytes of an 8-bit grey image.
pub fn png_l8(width: u32, height: u32, pixels: &[u8]) -> Result<Vec<u8>> {
    encode(width, height, pixels, image::ExtendedColorType::L8)
}

fn encode(w: u32, h: u32, px: &[u8], ty: image::ExtendedColorType) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(px, w, h, ty)
        .map_err(|e| Error::internal(format!("PNG encoding of a {w}x{h} image: {e}")))?;
    Ok(out)
}

/// The gaze contract as pretty JSON.
pub fn gaze_json(g: &GazeContract) -> Result<String> {
    serde_json::to_string_pretty(g).map_err(|e| Error::internal(format!("gaze JSON: {e}")))
}

/// Writes `base_skin.png`, `iris.png`, `brow_lash.png`, `eye_mask.png` and `gaze.json` into `dir`
/// (created if missing), plus any `extra` files (name, bytes); returns the paths written.
pub fn write_layers(
    dir: &Path,
    layers: &FaceLayers,
    extra: &[(&str, Vec<u8>)],
) -> Result<Vec<std::path::PathBuf>> {
    let (w, h) = (layers.width, layers.height);
    let mut files: Vec<(&str, Vec<u8>)> = vec![
        ("base_skin.png", png_rgba8(w, h, &layers.base_skin)?),
        ("iris.png", png_rgba8(w, h, &layers.iris)?),
        ("brow_lash.png", png_rgba8(w, h, &layers.brow_lash)?),
        ("eye_mask.png", png_l8(w, h, &layers.eye_mask)?),
        ("gaze.json", gaze_json(&layers.gaze)?.into_bytes()),
    ];
    files.extend(extra.iter().cloned());
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir.display(), e))?;
    let mut out = Vec::new();
    for (name, bytes) in files {
        let p = dir.join(name);
        crate::io::write_atomic(&p, &bytes)?;
        out.push(p);
    }
    Ok(out)
}

/// Writes the face input of the learned-model slot (the crop `[x0, y0, w, h]` of a `texture_size` body
/// texture: `rgba` and `classes` at `w x h`) into `dir` (created if missing): `crop.png` (RGBA8
/// sRGB), `classes.png` (8-bit grey, the class values) and `crop_to_uv.json` (`width`, `height`, `crop`
/// `[x0, y0, w, h]` in body texels, `texture_size`, `crop_to_uv` row-major 2x3 and the pixel convention);
/// returns the paths written. Everything is encoded before anything is written.
pub fn write_face_input(
    dir: &Path,
    rgba: &[u8],
    classes: &[u8],
    crop: [u32; 4],
    texture_size: u32,
    crop_to_uv: [f32; 6],
) -> Result<Vec<std::path::PathBuf>> {
    let [_, _, width, height] = crop;
    let json = serde_json::json!({
        "width": width,
        "height": height,
        "crop": crop,
        "texture_size": texture_size,
        "crop_to_uv": crop_to_uv,
        "convention": "uv = [[m0, m1, m2], [m3, m4, m5]] * (x, y, 1) for continuous crop pixel coordinates: \
                       pixel (i, j) covers [i, i+1) x [j, j+1), its centre is (i + 0.5, j + 0.5); uv as glTF's (v down)",
        "layers": "give brow_lash.png, base_skin.png and iris.png (RGBA8, this width x height) to --face-layers",
    });
    let files: Vec<(&str, Vec<u8>)> = vec![
        ("crop.png", png_rgba8(width, height, rgba)?),
        ("classes.png", png_l8(width, height, classes)?),
        (
            "crop_to_uv.json",
            serde_json::to_string_pretty(&json)
                .map_err(|e| Error::internal(format!("crop_to_uv JSON: {e}")))?
                .into_bytes(),
        ),
    ];
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir.display(), e))?;
    let mut out = Vec::new();
    for (name, bytes) in files {
        let p = dir.join(name);
        crate::io::write_atomic(&p, &bytes)?;
        out.push(p);
    }
    Ok(out)
}

/// Reads `brow_lash.png`, `base_skin.png` and `iris.png` (StdGEN++'s frame order) from `dir` as RGBA8,
/// each required to be `width x height`; errors name the file and its size.
pub fn read_face_layers(dir: &Path, width: u32, height: u32) -> Result<[Vec<u8>; 3]> {
    let read = |name: &str| -> Result<Vec<u8>> {
        let p = dir.join(name);
        let img = read_rgba8(&p)?;
        if (img.width, img.height) != (width, height) {
            return Err(Error::invalid(format!(
                "{}: {}x{} pixels; face layers must be the face crop's {width}x{height}",
                p.display(),
                img.width,
                img.height
            )));
        }
        Ok(img.pixels)
    };
    Ok([
        read("brow_lash.png")?,
        read("base_skin.png")?,
        read("iris.png")?,
    ])
}
