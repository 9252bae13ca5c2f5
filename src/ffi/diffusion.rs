//! The diffusion front end through the C ABI: load the canonicalization and multi-view pipelines, and
//! generate a layered character from one picture (canonicalization -> six views -> S-LRM), with progress
//! and cancel per denoising step and the intermediate images kept in the result.

use super::job::{stdgen_job, submit};
use super::{
    abi_struct, boundary, generate_options, handle, null, read_desc, release, share,
    stdgen_context, stdgen_generate_desc, stdgen_image, stdgen_model, stdgen_result, stdgen_status,
    Failure, HostProgress, STDGEN_DIFFUSION_DESC_SIZE_V2, STDGEN_PICTURE_DESC_SIZE_V2,
    STDGEN_PIXEL_RGB8, STDGEN_PIXEL_RGBA8, STDGEN_STATUS_INVALID_ARGUMENT,
};
use crate::extract::options::Stage;
use crate::nn::diffusion::WeightPrecision;
use crate::nn::diffusion::{canonicalize, multiview, CanonicalizePipeline, MultiviewPipeline};
use crate::nn::image::{PixelFormat, PixelView};
use crate::pipeline::picture::{self, PictureOptions, CANONICALIZE_SIZE, MULTIVIEW_SIZE};
use crate::{pipeline, Error};
use std::ffi::c_char;
use std::sync::Arc;

/// `stdgen_diffusion_desc.kind`: the multi-view pipeline (A-pose image -> six views).
pub const STDGEN_DIFFUSION_MULTIVIEW: u32 = 1;
/// `stdgen_diffusion_desc.kind`: the canonicalization pipeline (any pose -> A-pose image).
pub const STDGEN_DIFFUSION_CANONICALIZE: u32 = 2;

/// `stdgen_result_picture_image` `which`: the A-pose image (index 0).
pub const STDGEN_PICTURE_APOSE: u32 = 0;
/// `stdgen_result_picture_image` `which`: the generated normal views (index 0..5, camera order).
pub const STDGEN_PICTURE_NORMAL: u32 = 1;
/// `stdgen_result_picture_image` `which`: the generated colour views (index 0..5, camera order).
pub const STDGEN_PICTURE_COLOR: u32 = 2;

/// How to load a diffusion pipeline. Zero-initialise and set `struct_size = sizeof(stdgen_diffusion_desc)`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_diffusion_desc {
    /// `sizeof(stdgen_diffusion_desc)`; at least `STDGEN_DIFFUSION_DESC_SIZE_V2`.
    pub struct_size: u32,
    /// `STDGEN_DIFFUSION_MULTIVIEW` or `STDGEN_DIFFUSION_CANONICALIZE`.
    pub kind: u32,
    /// UTF-8 path of the pipeline folder (the StdGEN-multiview / StdGEN-canonicalize layout).
    pub path: *const c_char,
    /// `STDGEN_DIFFUSION_HALF`: store the conv and Linear weights as float16 on the device (half the
    /// device memory; the sums stay float32). `STDGEN_DIFFUSION_FLOAT32`: store them as float32. 0: as each
    /// component's file stores them (float16 for folders `stdgen convert` wrote at full size).
    pub flags: u32,
    /// Zero.
    pub reserved: u32,
}
abi_struct!(stdgen_diffusion_desc, STDGEN_DIFFUSION_DESC_SIZE_V2, reserved: u32);

/// `stdgen_diffusion_desc.flags`: float16 weight storage.
pub const STDGEN_DIFFUSION_HALF: u32 = 1 << 0;
/// `stdgen_diffusion_desc.flags`: float32 weight storage, whatever the folder stores.
pub const STDGEN_DIFFUSION_FLOAT32: u32 = 1 << 1;

/// A loaded diffusion pipeline on a context's device. Opaque; shareable between threads.
pub struct stdgen_diffusion {
    kind: Kind,
}

enum Kind {
    Multiview(Box<MultiviewPipeline>),
    Canonicalize(Box<CanonicalizePipeline>),
}

/// The settings of a generation from a picture. All-zero means the released settings.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_picture_desc {
    /// `sizeof(stdgen_picture_desc)`; at least `STDGEN_PICTURE_DESC_SIZE_V2`.
    pub struct_size: u32,
    /// Denoising steps of both pipelines (0: the released 40; at most 1000).
    pub steps: u32,
    /// Seed of the noise (the same seed gives the same character on the same device).
    pub seed: u64,
    /// Canonicalization guidance (0: the released 5).
    pub canonicalize_guidance: f32,
    /// Multi-view guidance (0: the released 3).
    pub multiview_guidance: f32,
    /// Canonicalization image height and width (0: the released 1024 x 640; multiples of 64).
    pub canonicalize_height: u32,
    /// See `canonicalize_height`.
    pub canonicalize_width: u32,
    /// Multi-view image height and width (0: the released 1024 x 576; multiples of 64).
    pub multiview_height: u32,
    /// See `multiview_height`.
    pub multiview_width: u32,
}
abi_struct!(stdgen_picture_desc, STDGEN_PICTURE_DESC_SIZE_V2, multiview_width: u32);

/// The intermediate images of a generation from a picture, as RGBA8 (opaque), kept in the result.
pub(crate) struct PictureImages {
    apose: (Vec<u8>, [usize; 2]),
    normal: Vec<Vec<u8>>,
    color: Vec<Vec<u8>>,
    views_size: [usize; 2],
}

fn rgba8(rgb: &[f32], [h, w]: [usize; 2]) -> Vec<u8> {
    let n = h * w;
    let mut out = vec![255u8; 4 * n];
    for i in 0..n {
        for c in 0..3 {
            out[4 * i + c] = (rgb[c * n + i].clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    }
    out
}

impl PictureImages {
    fn new(s: &picture::PictureStages, views: usize) -> PictureImages {
        let per = 3 * s.views_size[0] * s.views_size[1];
        let view = |j: usize| rgba8(&s.views[j * per..(j + 1) * per], s.views_size);
        PictureImages {
            apose: (rgba8(&s.apose, s.apose_size), s.apose_size),
            normal: (0..views).map(view).collect(),
            color: (views..2 * views).map(view).collect(),
            views_size: s.views_size,
        }
    }
}

/// Loads a diffusion pipeline (`desc.kind`) from its folder onto `ctx`'s device; every component checks
/// its keys and shapes. Writes `*out` only on success.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT, IO, FORMAT, WEIGHT_MISMATCH, OUT_OF_MEMORY,
/// DEVICE_ERROR, INTERNAL.
/// Thread-safe. The pipeline may be shared between threads.
#[no_mangle]
pub unsafe extern "C" fn stdgen_diffusion_load(
    ctx: *const stdgen_context,
    desc: *const stdgen_diffusion_desc,
    out: *mut *mut stdgen_diffusion,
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
        let path = unsafe { super::model::path_arg(d.path, "desc.path") }?;
        let precision = match d.flags {
            0 => WeightPrecision::Stored,
            STDGEN_DIFFUSION_HALF => WeightPrecision::F16,
            STDGEN_DIFFUSION_FLOAT32 => WeightPrecision::F32,
            f => {
                return Err(Error::invalid(format!(
                    "desc.flags = {f:#x}: expected 0, STDGEN_DIFFUSION_HALF (1) or STDGEN_DIFFUSION_FLOAT32 (2)"
                ))
                .into())
            }
        };
        let kind = match d.kind {
            STDGEN_DIFFUSION_MULTIVIEW => {
                Kind::Multiview(Box::new(MultiviewPipeline::load_with(&ctx.gpu, &path, precision)?))
            }
            STDGEN_DIFFUSION_CANONICALIZE => Kind::Canonicalize(Box::new(
                CanonicalizePipeline::load_with(&ctx.gpu, &path, precision)?,
            )),
            k => {
                return Err(Error::invalid(format!(
                    "desc.kind = {k} is not STDGEN_DIFFUSION_MULTIVIEW (1) or STDGEN_DIFFUSION_CANONICALIZE (2)"
                ))
                .into())
            }
        };
        // SAFETY: out is non-null.
        unsafe {
            *out = Arc::into_raw(Arc::new(stdgen_diffusion { kind })) as *mut stdgen_diffusion
        };
        Ok(())
    })
}

/// Releases a diffusion pipeline; NULL does nothing. Returns no status; the handle is invalid afterwards
/// (no other thread may be using it).
#[no_mangle]
pub unsafe extern "C" fn stdgen_diffusion_destroy(pipeline: *mut stdgen_diffusion) {
    let _ = boundary(|| {
        // SAFETY: NULL or from stdgen_diffusion_load, destroyed once.
        unsafe { release(pipeline as *const stdgen_diffusion) };
        Ok(())
    });
}

/// The picture options of `d` over the released settings.
fn picture_options(d: &stdgen_picture_desc) -> Result<PictureOptions, Failure> {
    let size = |h: u32, w: u32, default: [usize; 2]| match (h, w) {
        (0, 0) => default,
        _ => [h as usize, w as usize],
    };
    let mut c = canonicalize::released_options();
    let mut m = multiview::released_options();
    if d.steps != 0 {
        c.steps = d.steps as usize;
        m.steps = d.steps as usize;
    }
    if d.canonicalize_guidance != 0.0 {
        c.guidance = d.canonicalize_guidance;
    }
    if d.multiview_guidance != 0.0 {
        m.guidance = d.multiview_guidance;
    }
    c.check()?;
    m.check()?;
    Ok(PictureOptions {
        canonicalize: c,
        multiview: m,
        seed: d.seed,
        canonicalize_size: size(
            d.canonicalize_height,
            d.canonicalize_width,
            CANONICALIZE_SIZE,
        ),
        multiview_size: size(d.multiview_height, d.multiview_width, MULTIVIEW_SIZE),
    })
}

/// A generation from a picture with every argument checked and the picture copied: run now
/// (`stdgen_generate_from_picture`) or on a job's thread (`stdgen_job_submit_picture`). Holds its own
/// references to the context, the model and the pipelines.
struct PictureRun {
    ctx: Arc<stdgen_context>,
    model: Arc<stdgen_model>,
    canonicalize: Option<Arc<stdgen_diffusion>>,
    multiview: Arc<stdgen_diffusion>,
    pixels: Vec<u8>,
    width: usize,
    height: usize,
    format: PixelFormat,
    opts: crate::pipeline::GenerateOptions,
    popts: PictureOptions,
    host: HostProgress,
}

impl PictureRun {
    /// Checks the arguments of `stdgen_generate_from_picture` (all but `out`) and copies the picture.
    ///
    /// # Safety
    /// The pointers as the header states for `stdgen_generate_from_picture`.
    #[allow(clippy::too_many_arguments)]
    unsafe fn prepare(
        ctx: *const stdgen_context,
        model: *const stdgen_model,
        canonicalize: *const stdgen_diffusion,
        multiview: *const stdgen_diffusion,
        picture: *const stdgen_image,
        picture_desc: *const stdgen_picture_desc,
        desc: *const stdgen_generate_desc,
    ) -> Result<PictureRun, Failure> {
        // SAFETY: per the header.
        unsafe { handle(ctx, "ctx") }?;
        // SAFETY: per the header.
        unsafe { handle(model, "model") }?;
        // SAFETY: per the header.
        if let Kind::Canonicalize(_) = &unsafe { handle(multiview, "multiview") }?.kind {
            return Err(Error::invalid(
                "multiview is a canonicalization pipeline (load it with STDGEN_DIFFUSION_MULTIVIEW)",
            )
            .into());
        }
        if !canonicalize.is_null() {
            // SAFETY: non-NULL, from stdgen_diffusion_load per the header.
            if let Kind::Multiview(_) = &unsafe { handle(canonicalize, "canonicalize") }?.kind {
                return Err(Error::invalid(
                    "canonicalize is a multi-view pipeline (load it with STDGEN_DIFFUSION_CANONICALIZE)",
                )
                .into());
            }
        }
        // SAFETY: per the header.
        let p = unsafe { read_desc(picture, "picture") }?;
        // SAFETY: per the header.
        let pd = unsafe { read_desc(picture_desc, "picture_desc") }?;
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "desc") }?;
        let format = match p.format {
            STDGEN_PIXEL_RGBA8 => PixelFormat::Rgba8,
            STDGEN_PIXEL_RGB8 => PixelFormat::Rgb8,
            f => {
                return Err(Error::invalid(format!(
                    "picture.format = {f} is not STDGEN_PIXEL_RGBA8 (1) or STDGEN_PIXEL_RGB8 (2)"
                ))
                .into())
            }
        };
        if p.pixels.is_null() {
            return Err(null("picture.pixels"));
        }
        let len = p.row_stride as usize * p.height as usize;
        // SAFETY: the caller guarantees row_stride * height readable bytes.
        let data = unsafe { std::slice::from_raw_parts(p.pixels, len) };
        let view = PixelView {
            data,
            width: p.width as usize,
            height: p.height as usize,
            stride: p.row_stride as usize,
            format,
        };
        view.validate()
            .map_err(|e| Error::invalid(format!("picture: {}", e.message())))?;
        // The rows without their padding.
        let row = view.width * format.bytes_per_pixel();
        let pixels = (0..view.height)
            .flat_map(|y| &data[y * view.stride..y * view.stride + row])
            .copied()
            .collect();
        let opts = generate_options(&d)?;
        let popts = picture_options(&pd)?;
        // SAFETY: live handles, checked above.
        let (ctx, model, multiview) = unsafe { (share(ctx), share(model), share(multiview)) };
        // SAFETY: as above.
        let canonicalize = (!canonicalize.is_null()).then(|| unsafe { share(canonicalize) });
        Ok(PictureRun {
            ctx,
            model,
            canonicalize,
            multiview,
            pixels,
            width: view.width,
            height: view.height,
            format,
            opts,
            popts,
            host: HostProgress::new(&d),
        })
    }

    /// Runs the generation; `report(stage, fraction)` sees every progress point and returning false
    /// cancels (the caller's callback is called too).
    fn run(&self, report: &mut dyn FnMut(Stage, f32) -> bool) -> Result<stdgen_result, Failure> {
        let (Kind::Multiview(mv), canon) = (
            &self.multiview.kind,
            self.canonicalize.as_ref().map(|c| &c.kind),
        ) else {
            return Err(Error::internal("multiview is not a multi-view pipeline").into());
        };
        let canon = match canon {
            None => None,
            Some(Kind::Canonicalize(c)) => Some(&**c),
            Some(Kind::Multiview(_)) => {
                return Err(Error::internal("canonicalize is a multi-view pipeline").into())
            }
        };
        let host = &self.host;
        let mut report = |s: Stage, f: f32| report(s, f) && host.report(s, f);
        let view = PixelView {
            data: &self.pixels,
            width: self.width,
            height: self.height,
            stride: self.width * self.format.bytes_per_pixel(),
            format: self.format,
        };
        let stages =
            picture::picture_to_views(canon, mv, &view, &self.popts, &mut |s, done, total| {
                let stage = if s == 0 {
                    Stage::Canonicalize
                } else {
                    Stage::Multiview
                };
                report(stage, done as f32 / total.max(1) as f32)
            })?;
        let model = &self.model.model;
        let size = model.config().input_image_size;
        let views = picture::slrm_views(&stages.views, mv.views(), stages.views_size, size)?;
        let c =
            pipeline::generate_from_views(&self.ctx.gpu, model, &views, &self.opts, &mut report)?;
        Ok(stdgen_result::with_pictures(
            c,
            PictureImages::new(&stages, mv.views()),
        ))
    }
}

/// Generates a layered character from one picture, blocking the calling thread: canonicalization with
/// `canonicalize` (NULL when the picture already is an A-pose front image), the six views with
/// `multiview`, then `model` (the S-LRM) as `stdgen_generate_from_images` does. `picture` is RGBA8
/// (alpha is the matte) or RGB8. `picture_desc` holds the sampler settings (all-zero: released), `desc`
/// the generation options; its progress callback reports `STDGEN_STAGE_CANONICALIZE` and
/// `STDGEN_STAGE_MULTIVIEW` after every denoising step (returning non-zero cancels between steps), then the
/// network and extraction stages. The A-pose image and the views stay in the result
/// (`stdgen_result_picture_image`). Writes `*out` only on success. `stdgen_job_submit_picture` runs the
/// same on a thread of stdgen's.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT, OVER_BUDGET, OUT_OF_MEMORY, DEVICE_ERROR,
/// DEVICE_LOST, CANCELLED, INTERNAL.
/// Thread-safe: contexts, models and pipelines may serve several threads at once.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn stdgen_generate_from_picture(
    ctx: *const stdgen_context,
    model: *const stdgen_model,
    canonicalize: *const stdgen_diffusion,
    multiview: *const stdgen_diffusion,
    picture: *const stdgen_image,
    picture_desc: *const stdgen_picture_desc,
    desc: *const stdgen_generate_desc,
    out: *mut *mut stdgen_result,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let run = unsafe {
            PictureRun::prepare(
                ctx,
                model,
                canonicalize,
                multiview,
                picture,
                picture_desc,
                desc,
            )
        }?;
        if out.is_null() {
            return Err(null("out"));
        }
        let r = run.run(&mut |_, _| true)?;
        // SAFETY: out is non-null.
        unsafe { *out = Arc::into_raw(Arc::new(r)) as *mut stdgen_result };
        Ok(())
    })
}

/// Starts `stdgen_generate_from_picture(ctx, model, canonicalize, multiview, picture, picture_desc, desc)`
/// as a job and returns at once with `*job`. Every argument is checked now (its errors are returned here,
/// nothing is started) and the picture is copied (the caller's pixels may be freed on return); the
/// progress callback, if any, is called on the job's thread and may cancel too. `stdgen_job_poll` reports
/// the denoising steps as `STDGEN_STAGE_CANONICALIZE` and `STDGEN_STAGE_MULTIVIEW`, and
/// `stdgen_job_cancel` stops the job between steps. The job holds its own references to `ctx`, `model`
/// and the pipelines; its result keeps the intermediate images (`stdgen_result_picture_image`).
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT, OVER_BUDGET, OUT_OF_MEMORY, INTERNAL.
/// Thread-safe: several jobs may run at once on one context, model and pipeline.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn stdgen_job_submit_picture(
    ctx: *const stdgen_context,
    model: *const stdgen_model,
    canonicalize: *const stdgen_diffusion,
    multiview: *const stdgen_diffusion,
    picture: *const stdgen_image,
    picture_desc: *const stdgen_picture_desc,
    desc: *const stdgen_generate_desc,
    job: *mut *mut stdgen_job,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let run = unsafe {
            PictureRun::prepare(
                ctx,
                model,
                canonicalize,
                multiview,
                picture,
                picture_desc,
                desc,
            )
        }?;
        if job.is_null() {
            return Err(null("job"));
        }
        submit(job, move |rep| {
            run.run(&mut |s, f| rep.report(super::stage_code(s), f))
        })
    })
}

/// A view of one of a picture generation's intermediate images (`which`: `STDGEN_PICTURE_APOSE` with
/// index 0, `STDGEN_PICTURE_NORMAL` / `STDGEN_PICTURE_COLOR` with index 0..5) as RGBA8 in `*out` (set
/// `out->struct_size` first). The pixels stay valid until the result is destroyed. A result not made by
/// `stdgen_generate_from_picture` has none: INVALID_ARGUMENT.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT.
/// Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_picture_image(
    result: *const stdgen_result,
    which: u32,
    index: u32,
    out: *mut stdgen_image,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header: out is NULL or points to a stdgen_image whose struct_size the caller set.
        let n = unsafe { super::out_size(out, "out") }?;
        let pics = r.pictures.as_ref().ok_or_else(|| {
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                "the result was not generated from a picture (no intermediate images)".into(),
            )
        })?;
        let (px, [h, w]) = match (which, index) {
            (STDGEN_PICTURE_APOSE, 0) => (&pics.apose.0, pics.apose.1),
            (STDGEN_PICTURE_NORMAL, i) if (i as usize) < pics.normal.len() => {
                (&pics.normal[i as usize], pics.views_size)
            }
            (STDGEN_PICTURE_COLOR, i) if (i as usize) < pics.color.len() => {
                (&pics.color[i as usize], pics.views_size)
            }
            _ => {
                return Err(Error::invalid(format!(
                    "picture image which = {which}, index = {index}: expected APOSE (0) with index 0, or \
                     NORMAL (1) / COLOR (2) with index below {}",
                    pics.normal.len()
                ))
                .into())
            }
        };
        let v = stdgen_image {
            struct_size: n as u32,
            format: STDGEN_PIXEL_RGBA8,
            pixels: px.as_ptr(),
            width: w as u32,
            height: h as u32,
            row_stride: 4 * w as u32,
            reserved: 0,
        };
        // SAFETY: out holds n bytes (checked by out_size).
        unsafe { super::write_out(out, v, n) };
        Ok(())
    })
}

const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<stdgen_diffusion>();
};
