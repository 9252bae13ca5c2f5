//! Models through the C ABI: load S-LRM weights once, generate from six host images many times.

use super::{
    abi_struct, boundary, generate_options, handle, null, read_desc, release, stdgen_context,
    stdgen_generate_desc, stdgen_result, stdgen_status, Failure, HostProgress,
    STDGEN_IMAGE_SIZE_V2, STDGEN_MODEL_DESC_SIZE_V2,
};
use crate::nn::image::{input_view_from_pixels, PixelFormat, PixelView};
use crate::nn::model::Model;
use crate::pipeline;
use crate::Error;
use std::ffi::{c_char, CStr};
use std::path::PathBuf;
use std::sync::Arc;

/// `stdgen_image.format`: 4 bytes per pixel, R, G, B, A (straight alpha; composited on white).
pub const STDGEN_PIXEL_RGBA8: u32 = 1;
/// `stdgen_image.format`: 3 bytes per pixel, R, G, B.
pub const STDGEN_PIXEL_RGB8: u32 = 2;

/// How to load a model. Zero-initialise and set `struct_size = sizeof(stdgen_model_desc)`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_model_desc {
    /// `sizeof(stdgen_model_desc)`; at least `STDGEN_MODEL_DESC_SIZE_V2`.
    pub struct_size: u32,
    /// UTF-8 path of the weights (safetensors written by `stdgen convert`).
    pub path: *const c_char,
    /// Optional UTF-8 path of the StdGEN++ face adapter (LoRA tensors only), or NULL.
    pub face_path: *const c_char,
}
abi_struct!(stdgen_model_desc, STDGEN_MODEL_DESC_SIZE_V2, face_path: *const c_char);

/// Loaded S-LRM weights on a context's device. Opaque; reference-counted inside (jobs keep theirs alive).
pub struct stdgen_model {
    pub(crate) model: Model,
}

/// One input view in host memory. Any size: views are composited on white and resized to the model's input
/// size the way the reference does. In an array of views every entry has the same `struct_size`, and the
/// entries are that many bytes apart.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_image {
    /// `sizeof(stdgen_image)`; at least `STDGEN_IMAGE_SIZE_V2`.
    pub struct_size: u32,
    /// `STDGEN_PIXEL_*`.
    pub format: u32,
    /// Top-left pixel first.
    pub pixels: *const u8,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bytes between the starts of two rows (>= width * bytes per pixel).
    pub row_stride: u32,
    /// Zero.
    pub reserved: u32,
}
abi_struct!(stdgen_image, STDGEN_IMAGE_SIZE_V2, reserved: u32);

pub(crate) unsafe fn path_arg(p: *const c_char, what: &str) -> Result<PathBuf, Failure> {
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
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT, IO, FORMAT, WEIGHT_MISMATCH, OUT_OF_MEMORY,
/// DEVICE_ERROR, INTERNAL.
/// Thread-safe. The model may be shared between threads and used by several generations at once.
#[no_mangle]
pub unsafe extern "C" fn stdgen_model_load(
    ctx: *const stdgen_context,
    desc: *const stdgen_model_desc,
    out: *mut *mut stdgen_model,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let ctx = unsafe { handle(ctx, "ctx") }?;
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
        let model = pipeline::load_model(&ctx.gpu, &path, face.as_deref())?;
        // SAFETY: out is non-null.
        unsafe { *out = Arc::into_raw(Arc::new(stdgen_model { model })) as *mut stdgen_model };
        Ok(())
    })
}

/// Releases the caller's reference to a model; NULL does nothing. Jobs still using it keep it alive until
/// they end.
///
/// Returns no status. Thread-safe, but the caller's handle is invalid afterwards: no other thread may be
/// using it (a synchronous `stdgen_generate_from_images` with it must have returned).
#[no_mangle]
pub unsafe extern "C" fn stdgen_model_destroy(model: *mut stdgen_model) {
    let _ = boundary(|| {
        // SAFETY: model is NULL or came from stdgen_model_load and is destroyed once.
        unsafe { release(model as *const stdgen_model) };
        Ok(())
    });
}

/// Validates `views[0..view_count]` and converts them to the model's input (so a job needs nothing of the
/// caller's memory after submission).
///
/// # Safety
/// `views` is NULL or holds `view_count` entries of `views[0].struct_size` bytes each.
pub(crate) unsafe fn input_views(
    model: &Model,
    views: *const stdgen_image,
    view_count: u32,
) -> Result<Vec<f32>, Failure> {
    if views.is_null() {
        return Err(null("views"));
    }
    if view_count != crate::nn::cameras::N_VIEWS as u32 {
        return Err(Error::invalid(format!(
            "view_count = {view_count}; the model takes exactly 6 views"
        ))
        .into());
    }
    // SAFETY: non-NULL; the first entry starts with its struct_size.
    let stride = unsafe { (views as *const u32).read_unaligned() };
    let size = model.config().input_image_size;
    let mut images = Vec::with_capacity(6 * 3 * size * size);
    for i in 0..view_count as usize {
        let what = format!("views[{i}]");
        // SAFETY: views holds view_count entries `stride` bytes apart.
        let p = unsafe { (views as *const u8).add(i * stride as usize) } as *const stdgen_image;
        // SAFETY: as above; read_desc checks the entry's struct_size.
        let v = unsafe { read_desc(p, &what) }?;
        if v.struct_size != stride {
            return Err(Error::invalid(format!(
                "{what}.struct_size = {} differs from views[0].struct_size = {stride}",
                v.struct_size
            ))
            .into());
        }
        let (format, bpp) = match v.format {
            STDGEN_PIXEL_RGBA8 => (PixelFormat::Rgba8, 4u64),
            STDGEN_PIXEL_RGB8 => (PixelFormat::Rgb8, 3u64),
            f => {
                return Err(Error::invalid(format!(
                    "{what}.format = {f} is not STDGEN_PIXEL_RGBA8 (1) or STDGEN_PIXEL_RGB8 (2)"
                ))
                .into())
            }
        };
        if v.pixels.is_null() {
            return Err(null(&format!("{what}.pixels")));
        }
        if v.width == 0 || v.height == 0 {
            return Err(
                Error::invalid(format!("{what} is {}x{} pixels", v.width, v.height)).into(),
            );
        }
        if (v.row_stride as u64) < v.width as u64 * bpp {
            return Err(Error::invalid(format!(
                "{what}.row_stride = {} is less than width {} x {bpp} bytes",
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
            Error::InvalidArgument(m) => Error::InvalidArgument(format!("{what}: {m}")),
            e => e,
        })?);
    }
    Ok(images)
}

/// Generates a layered character from six views (`views[0..6]`, in the order of the StdGEN cameras:
/// azimuth 0 = front, 45, 90, 180, 270, 315) with `model`, blocking the calling thread
/// (`stdgen_job_submit_images` does the same on a thread of stdgen's). `desc` as for
/// `stdgen_generate_reference`; its progress callback also reports the network (`STDGEN_STAGE_NETWORK`).
/// Writes `*out` only on success.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT, OVER_BUDGET, OUT_OF_MEMORY, DEVICE_ERROR,
/// DEVICE_LOST, CANCELLED, INTERNAL.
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
        // SAFETY: per the header.
        let ctx = unsafe { handle(ctx, "ctx") }?;
        // SAFETY: per the header.
        let model = &unsafe { handle(model, "model") }?.model;
        if views.is_null() {
            return Err(null("views"));
        }
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "desc") }?;
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: per the header.
        let images = unsafe { input_views(model, views, view_count) }?;
        let opts = generate_options(&d)?;
        let host = HostProgress::new(&d);
        let c = pipeline::generate_from_views(&ctx.gpu, model, &images, &opts, &mut |s, f| {
            host.report(s, f)
        })?;
        // SAFETY: out is non-null.
        unsafe { *out = stdgen_result::new_handle(c) };
        Ok(())
    })
}

// The header promises that contexts and models may be shared between threads.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<super::stdgen_context>();
    shareable::<stdgen_model>();
};
