//! Models through the C ABI: load S-LRM weights once, generate from six host images many times.

use super::{
    boundary, generate_options, null, read_desc, stdgen_context, stdgen_generate_desc,
    stdgen_result, stdgen_status, Failure,
};
use crate::nn::image::{input_view_from_pixels, PixelFormat, PixelView};
use crate::nn::model::Model;
use crate::pipeline;
use crate::Error;
use std::ffi::{c_char, CStr};
use std::path::PathBuf;

/// `stdgen_image.format`: 4 bytes per pixel, R, G, B, A (straight alpha; composited on white).
pub const STDGEN_PIXEL_RGBA8: u32 = 1;
/// `stdgen_image.format`: 3 bytes per pixel, R, G, B.
pub const STDGEN_PIXEL_RGB8: u32 = 2;

/// How to load a model. Zero-initialise and set `struct_size = sizeof(stdgen_model_desc)`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_model_desc {
    /// `sizeof(stdgen_model_desc)`.
    pub struct_size: u32,
    /// UTF-8 path of the weights (safetensors written by `stdgen convert`).
    pub path: *const c_char,
    /// Optional UTF-8 path of the StdGEN++ face adapter (LoRA tensors only), or NULL.
    pub face_path: *const c_char,
}

/// Loaded S-LRM weights on a context's device. Opaque.
pub struct stdgen_model {
    pub(crate) model: Model,
}

/// One input view in host memory. Any size: views are composited on white and resized to the model's input
/// size the way the reference does.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_image {
    /// Top-left pixel first.
    pub pixels: *const u8,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bytes between the starts of two rows (>= width * bytes per pixel).
    pub row_stride: u32,
    /// `STDGEN_PIXEL_*`.
    pub format: u32,
}

unsafe fn path_arg(p: *const c_char, what: &str) -> Result<PathBuf, Failure> {
    if p.is_null() {
        return Err(null(what));
    }
    // SAFETY: NUL-terminated string per the header.
    let s = unsafe { CStr::from_ptr(p) }
        .to_str()
        .map_err(|_| Error::invalid(format!("{what} is not valid UTF-8")))?;
    if s.is_empty() {
        return Err(Error::invalid(format!("{what} is empty")).into());
    }
    Ok(PathBuf::from(s))
}

/// Loads a model onto `ctx`'s device (LoRA merged at load). Writes `*out` only on success; every missing,
/// unexpected or mis-shaped tensor is reported by name (`STDGEN_STATUS_WEIGHT_MISMATCH`).
///
/// Thread-safe. The model may be shared between threads and used by several generations at once.
#[no_mangle]
pub unsafe extern "C" fn stdgen_model_load(
    ctx: *const stdgen_context,
    desc: *const stdgen_model_desc,
    out: *mut *mut stdgen_model,
) -> stdgen_status {
    boundary(|| {
        if ctx.is_null() {
            return Err(null("ctx"));
        }
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "desc") }?;
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: per the header.
        let path = unsafe { path_arg(d.path, "desc.path") }?;
        let face = if d.face_path.is_null() {
            None
        } else {
            // SAFETY: non-NULL, and per the header a NUL-terminated string.
            Some(unsafe { path_arg(d.face_path, "desc.face_path") }?)
        };
        // SAFETY: live context.
        let ctx = unsafe { &*ctx };
        let model = pipeline::load_model(&ctx.gpu, &path, face.as_deref())?;
        // SAFETY: out is non-null.
        unsafe { *out = Box::into_raw(Box::new(stdgen_model { model })) };
        Ok(())
    })
}

/// Destroys a model; NULL does nothing. No generation may be using it.
#[no_mangle]
pub unsafe extern "C" fn stdgen_model_destroy(model: *mut stdgen_model) {
    if model.is_null() {
        return;
    }
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: model came from stdgen_model_load and is destroyed once.
        drop(unsafe { Box::from_raw(model) });
    }));
}

/// Generates a layered character from six views (`views[0..6]`, in the order of the StdGEN cameras:
/// azimuth 0 = front, 45, 90, 180, 270, 315) with `model`. `desc` as for `stdgen_generate_reference`; its
/// progress callback also reports the network as stage 5. Writes `*out` only on success.
///
/// Thread-safe: one context and one model may serve several threads at once.
#[no_mangle]
pub unsafe extern "C" fn stdgen_generate_from_images(
    ctx: *const stdgen_context,
    model: *const stdgen_model,
    views: *const stdgen_image,
    view_count: u32,
    desc: *const stdgen_generate_desc,
    out: *mut *mut stdgen_result,
) -> stdgen_status {
    boundary(|| {
        if ctx.is_null() {
            return Err(null("ctx"));
        }
        if model.is_null() {
            return Err(null("model"));
        }
        if views.is_null() {
            return Err(null("views"));
        }
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "desc") }?;
        if out.is_null() {
            return Err(null("out"));
        }
        if view_count != crate::nn::cameras::N_VIEWS as u32 {
            return Err(Error::invalid(format!(
                "view_count = {view_count}; the model takes exactly 6 views"
            ))
            .into());
        }
        let opts = generate_options(&d)?;
        // SAFETY: live handles per the header.
        let (ctx, model) = unsafe { (&*ctx, &(*model).model) };
        let size = model.config().input_image_size;
        let mut images = Vec::with_capacity(6 * 3 * size * size);
        for i in 0..view_count as usize {
            // SAFETY: views holds view_count entries.
            let v = unsafe { *views.add(i) };
            let (format, bpp) = match v.format {
                STDGEN_PIXEL_RGBA8 => (PixelFormat::Rgba8, 4u64),
                STDGEN_PIXEL_RGB8 => (PixelFormat::Rgb8, 3u64),
                f => return Err(Error::invalid(format!("views[{i}].format = {f} is not STDGEN_PIXEL_RGBA8 (1) or STDGEN_PIXEL_RGB8 (2)")).into()),
            };
            if v.pixels.is_null() {
                return Err(null(&format!("views[{i}].pixels")));
            }
            if v.width == 0 || v.height == 0 {
                return Err(Error::invalid(format!(
                    "views[{i}] is {}x{} pixels",
                    v.width, v.height
                ))
                .into());
            }
            if (v.row_stride as u64) < v.width as u64 * bpp {
                return Err(Error::invalid(format!(
                    "views[{i}].row_stride = {} is less than width {} x {bpp} bytes",
                    v.row_stride, v.width
                ))
                .into());
            }
            let len = v.row_stride as usize * v.height as usize;
            // SAFETY: the caller guarantees row_stride * height readable bytes.
            let data = unsafe { std::slice::from_raw_parts(v.pixels, len) };
            let view = PixelView {
                data,
                width: v.width as usize,
                height: v.height as usize,
                stride: v.row_stride as usize,
                format,
            };
            images.extend(input_view_from_pixels(&view, size).map_err(|e| match e {
                Error::InvalidArgument(m) => Error::InvalidArgument(format!("views[{i}]: {m}")),
                e => e,
            })?);
        }
        let mut progress = |stage: crate::extract::options::Stage, f: f32| match d.progress {
            // SAFETY: the host's callback with its own user data.
            Some(cb) => unsafe { cb(d.progress_user_data, stage as u32, f) == 0 },
            None => true,
        };
        let c = pipeline::generate_from_views(&ctx.gpu, model, &images, &opts, &mut progress)?;
        // SAFETY: out is non-null.
        unsafe { *out = Box::into_raw(Box::new(stdgen_result::new(c))) };
        Ok(())
    })
}

// The header promises that contexts and models may be shared between threads.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<super::stdgen_context>();
    shareable::<stdgen_model>();
};
