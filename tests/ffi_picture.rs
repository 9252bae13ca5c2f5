//! A layered character from one picture through the C ABI on the tiny golden pipelines (lavapipe,
//! validation on): `stdgen_diffusion_load` for both pipelines (`STDGEN_DIFFUSION_FLOAT32` and `_HALF`),
//! `stdgen_generate_from_picture` (progress reports every denoising step of canonicalization, then of the
//! multi-view pipeline, then the network and extraction; a non-zero return cancels between steps) and its
//! job form `stdgen_job_submit_picture` (checked at submit, picture copied, cancel between steps), the
//! intermediate images through `stdgen_result_picture_image`, and the refusals (swapped pipelines, bad
//! kinds and flags, absurd step counts and sizes, out-of-range image indices), with nothing written.

mod support;

use std::ffi::{c_void, CString};
use std::path::{Path, PathBuf};
use stdgen::ffi::*;
use support::ffi::{context, message};
use support::{golden_path, Golden};

fn load(
    ctx: *mut stdgen_context,
    kind: u32,
    path: &Path,
    flags: u32,
) -> Result<*mut stdgen_diffusion, u32> {
    let p = CString::new(path.to_str().unwrap()).unwrap();
    let d = stdgen_diffusion_desc {
        struct_size: std::mem::size_of::<stdgen_diffusion_desc>() as u32,
        kind,
        path: p.as_ptr(),
        flags,
        reserved: 0,
    };
    let mut out = std::ptr::null_mut();
    // SAFETY: live context, valid descriptor and out pointer.
    let st = unsafe { stdgen_diffusion_load(ctx, &d, &mut out) };
    if st == 0 {
        Ok(out)
    } else {
        assert!(out.is_null());
        Err(st)
    }
}

/// What the progress callback saw, and the report at which it asks to stop (0: never).
struct Seen {
    reports: Vec<(u32, f32)>,
    stop_at: usize,
}

unsafe extern "C" fn on_progress(user: *mut c_void, stage: u32, f: f32) -> i32 {
    // SAFETY: user is the test's Seen, alive for the call.
    let s = unsafe { &mut *(user as *mut Seen) };
    s.reports.push((stage, f));
    (s.stop_at != 0 && s.reports.len() >= s.stop_at) as i32
}

fn picture_desc(steps: u32) -> stdgen_picture_desc {
    stdgen_picture_desc {
        struct_size: std::mem::size_of::<stdgen_picture_desc>() as u32,
        steps,
        seed: 11,
        canonicalize_guidance: 0.0,
        multiview_guidance: 0.0,
        canonicalize_height: 128,
        canonicalize_width: 64,
        multiview_height: 128,
        multiview_width: 64,
    }
}

/// The generation settings of every test here (a 16x16x24 grid, the body only), reporting to `seen`.
fn generate_desc(seen: &mut Seen) -> stdgen_generate_desc {
    // SAFETY: all-zero is a valid generate descriptor (defaults).
    let zero: stdgen_generate_desc = unsafe { std::mem::zeroed() };
    stdgen_generate_desc {
        struct_size: std::mem::size_of::<stdgen_generate_desc>() as u32,
        grid_x: 16,
        grid_y: 16,
        grid_z: 24,
        layers: STDGEN_LAYER_BODY,
        progress: Some(on_progress),
        progress_user_data: seen as *mut Seen as *mut c_void,
        ..zero
    }
}

#[allow(clippy::too_many_arguments)]
fn generate(
    ctx: *mut stdgen_context,
    model: *const stdgen_model,
    canon: *const stdgen_diffusion,
    mv: *const stdgen_diffusion,
    pic: &stdgen_image,
    pd: &stdgen_picture_desc,
    seen: &mut Seen,
) -> Result<*mut stdgen_result, u32> {
    let d = generate_desc(seen);
    let mut out = std::ptr::null_mut();
    // SAFETY: live handles, valid descriptors, image and out pointer.
    let st = unsafe { stdgen_generate_from_picture(ctx, model, canon, mv, pic, pd, &d, &mut out) };
    if st == 0 {
        Ok(out)
    } else {
        assert!(out.is_null());
        Err(st)
    }
}

fn image_of(r: *const stdgen_result, which: u32, index: u32) -> Result<stdgen_image, u32> {
    // SAFETY: all-zero is valid for the view; the library fills it.
    let mut v: stdgen_image = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_image>() as u32;
    // SAFETY: live result, writable view.
    match unsafe { stdgen_result_picture_image(r, which, index, &mut v) } {
        0 => Ok(v),
        e => Err(e),
    }
}

#[test]
fn a_character_from_one_picture_through_the_c_abi() {
    let d = std::env::temp_dir().join(format!("stdgen-ffi-picture-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    // mv_tiny with the prompt embeddings file; the tiny S-LRM converted from its checkpoint.
    let mv_dir = support::diffusion::multiview_model(&d);
    let slrm = d.join("tiny.safetensors");
    support::diffusion::tiny_slrm(&slrm);
    let ctx = context();
    let sp = CString::new(slrm.to_str().unwrap()).unwrap();
    let md = stdgen_model_desc {
        struct_size: std::mem::size_of::<stdgen_model_desc>() as u32,
        path: sp.as_ptr(),
        face_path: std::ptr::null(),
    };
    let mut model = std::ptr::null_mut();
    // SAFETY: live context, valid descriptor and out pointer.
    assert_eq!(
        unsafe { stdgen_model_load(ctx, &md, &mut model) },
        0,
        "{}",
        message()
    );
    let canon_dir = PathBuf::from(golden_path("canon_tiny"));
    let canon = load(
        ctx,
        STDGEN_DIFFUSION_CANONICALIZE,
        &canon_dir,
        STDGEN_DIFFUSION_FLOAT32,
    )
    .unwrap();
    let mv = load(
        ctx,
        STDGEN_DIFFUSION_MULTIVIEW,
        &mv_dir,
        STDGEN_DIFFUSION_HALF,
    )
    .unwrap();

    // The picture: the golden canonicalization input on a transparent border.
    let img = Golden::open("canon_tiny/case.safetensors").f32("image");
    let (pw, ph) = (80usize, 150usize);
    let mut px = vec![0u8; 4 * pw * ph];
    for y in 0..128 {
        for x in 0..64 {
            let o = 4 * ((y + 9) * pw + x + 8);
            for ch in 0..3 {
                px[o + ch] = (img[(ch * 128 + y) * 64 + x] * 255.0).round() as u8;
            }
            px[o + 3] = 255;
        }
    }
    let pic = stdgen_image {
        struct_size: std::mem::size_of::<stdgen_image>() as u32,
        format: STDGEN_PIXEL_RGBA8,
        pixels: px.as_ptr(),
        width: pw as u32,
        height: ph as u32,
        row_stride: 4 * pw as u32,
        reserved: 0,
    };
    let mut seen = Seen {
        reports: Vec::new(),
        stop_at: 0,
    };
    let r =
        generate(ctx, model, canon, mv, &pic, &picture_desc(2), &mut seen).unwrap_or_else(|e| {
            panic!("status {e}: {}", message());
        });
    // Two canonicalization steps, two multi-view steps, then the network and extraction, in that order.
    let stages: Vec<u32> = seen.reports.iter().map(|r| r.0).collect();
    assert_eq!(
        &seen.reports[..4],
        &[
            (STDGEN_STAGE_CANONICALIZE, 0.5),
            (STDGEN_STAGE_CANONICALIZE, 1.0),
            (STDGEN_STAGE_MULTIVIEW, 0.5),
            (STDGEN_STAGE_MULTIVIEW, 1.0)
        ]
    );
    assert!(stages.contains(&STDGEN_STAGE_NETWORK) && stages.contains(&STDGEN_STAGE_EXTRACT));
    let mut count = 0;
    // SAFETY: live result, writable count.
    assert_eq!(unsafe { stdgen_result_layer_count(r, &mut count) }, 0);
    assert_eq!(count, 1);
    // The intermediate images: the A-pose image and six normal and six colour views, RGBA8 128x64.
    let a = image_of(r, STDGEN_PICTURE_APOSE, 0).unwrap();
    assert_eq!(
        (a.width, a.height, a.row_stride, a.format),
        (64, 128, 256, STDGEN_PIXEL_RGBA8)
    );
    for which in [STDGEN_PICTURE_NORMAL, STDGEN_PICTURE_COLOR] {
        for i in 0..6 {
            let v = image_of(r, which, i).unwrap();
            assert_eq!((v.width, v.height), (64, 128));
            // SAFETY: the view's pixels are row_stride * height bytes, alive with the result.
            let bytes =
                unsafe { std::slice::from_raw_parts(v.pixels, (v.row_stride * v.height) as usize) };
            assert!(bytes.chunks_exact(4).all(|p| p[3] == 255));
            assert!(bytes
                .chunks_exact(4)
                .any(|p| p[0] != p[1] || p[1] != p[2] || p[0] < 250));
        }
    }
    assert_eq!(
        image_of(r, STDGEN_PICTURE_COLOR, 6).unwrap_err(),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(message().contains("index = 6"), "{}", message());
    assert_eq!(
        image_of(r, 3, 0).unwrap_err(),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    // SAFETY: r came from stdgen_generate_from_picture, destroyed once.
    unsafe { stdgen_result_destroy(r) };

    // Cancel from the callback at the first multi-view step: CANCELLED, no result.
    let mut stop = Seen {
        reports: Vec::new(),
        stop_at: 3,
    };
    let e = generate(ctx, model, canon, mv, &pic, &picture_desc(2), &mut stop).unwrap_err();
    assert_eq!(e, STDGEN_STATUS_CANCELLED, "{}", message());
    assert_eq!(stop.reports.len(), 3);
    // A picture already in A-pose: no canonicalization pipeline, only multi-view steps.
    let mut seen = Seen {
        reports: Vec::new(),
        stop_at: 0,
    };
    let r = generate(
        ctx,
        model,
        std::ptr::null(),
        mv,
        &pic,
        &picture_desc(1),
        &mut seen,
    )
    .unwrap();
    assert_eq!(seen.reports[0], (STDGEN_STAGE_MULTIVIEW, 1.0));
    // SAFETY: as above.
    unsafe { stdgen_result_destroy(r) };

    // The same as a job: submit returns at once with every argument checked and the picture copied (the
    // caller's pixels are freed right after); the callback runs on the job's thread, poll ends at DONE,
    // and the result keeps the intermediate images.
    let mut on_job = Seen {
        reports: Vec::new(),
        stop_at: 0,
    };
    let gd = generate_desc(&mut on_job);
    let copy = px.clone();
    let pic_copy = stdgen_image {
        pixels: copy.as_ptr(),
        ..pic
    };
    let mut job = std::ptr::null_mut();
    // SAFETY: live handles, valid descriptors and out pointer.
    let st = unsafe {
        stdgen_job_submit_picture(
            ctx,
            model,
            canon,
            mv,
            &pic_copy,
            &picture_desc(1),
            &gd,
            &mut job,
        )
    };
    assert_eq!(st, 0, "{}", message());
    drop(copy);
    // SAFETY: live job.
    assert_eq!(unsafe { stdgen_job_wait(job, STDGEN_WAIT_FOREVER) }, 0);
    // SAFETY: zeroed progress with its size set; live job.
    let mut jp: stdgen_job_progress = unsafe { std::mem::zeroed() };
    jp.struct_size = std::mem::size_of::<stdgen_job_progress>() as u32;
    // SAFETY: as above.
    assert_eq!(unsafe { stdgen_job_poll(job, &mut jp) }, 0);
    assert_eq!(jp.state, STDGEN_JOB_DONE, "{}", message());
    let mut r = std::ptr::null_mut();
    // SAFETY: a done job, writable out pointer.
    assert_eq!(unsafe { stdgen_job_take_result(job, &mut r) }, 0);
    // SAFETY: from stdgen_job_submit_picture, destroyed once.
    unsafe { stdgen_job_destroy(job) };
    assert_eq!(
        &on_job.reports[..2],
        &[
            (STDGEN_STAGE_CANONICALIZE, 1.0),
            (STDGEN_STAGE_MULTIVIEW, 1.0)
        ]
    );
    assert_eq!(on_job.reports.last(), Some(&(STDGEN_STAGE_EXTRACT, 1.0)));
    assert_eq!(image_of(r, STDGEN_PICTURE_APOSE, 0).unwrap().width, 64);
    assert_eq!(image_of(r, STDGEN_PICTURE_COLOR, 5).unwrap().height, 128);
    // SAFETY: from stdgen_job_take_result, destroyed once.
    unsafe { stdgen_result_destroy(r) };
    // A refusal at submit starts nothing; a cancelled job ends CANCELLED without a result.
    let mut job = std::ptr::null_mut();
    // SAFETY: live handles (swapped), valid descriptors.
    let st = unsafe {
        stdgen_job_submit_picture(ctx, model, mv, canon, &pic, &picture_desc(1), &gd, &mut job)
    };
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(job.is_null());
    assert!(message().contains("multiview is a canonicalization pipeline"));
    let mut quiet = Seen {
        reports: Vec::new(),
        stop_at: 0,
    };
    let gd = generate_desc(&mut quiet);
    // SAFETY: live handles, valid descriptors and out pointer.
    let st = unsafe {
        stdgen_job_submit_picture(ctx, model, canon, mv, &pic, &picture_desc(3), &gd, &mut job)
    };
    assert_eq!(st, 0, "{}", message());
    // SAFETY: live job; a done or cancelled job, writable out pointer.
    unsafe {
        stdgen_job_cancel(job);
        assert_eq!(stdgen_job_wait(job, STDGEN_WAIT_FOREVER), 0);
        let mut r = std::ptr::null_mut();
        assert_eq!(stdgen_job_take_result(job, &mut r), STDGEN_STATUS_CANCELLED);
        assert!(r.is_null());
        stdgen_job_destroy(job);
    }
    assert!(
        quiet.reports.len() < 3,
        "the cancelled job ran on: {:?}",
        quiet.reports
    );

    // Refusals: swapped pipelines, absurd steps and sizes, bad kinds and flags.
    let mut none = Seen {
        reports: Vec::new(),
        stop_at: 0,
    };
    let e = generate(ctx, model, mv, canon, &pic, &picture_desc(1), &mut none).unwrap_err();
    assert_eq!(e, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(
        message().contains("multiview is a canonicalization pipeline"),
        "{}",
        message()
    );
    let e = generate(ctx, model, canon, mv, &pic, &picture_desc(5000), &mut none).unwrap_err();
    assert_eq!(e, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("steps is 5000"), "{}", message());
    let mut bad = picture_desc(1);
    bad.multiview_height = 100;
    let e = generate(ctx, model, canon, mv, &pic, &bad, &mut none).unwrap_err();
    assert_eq!(e, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("100x64"), "{}", message());
    assert!(none.reports.is_empty(), "refused runs reported progress");
    assert_eq!(
        load(ctx, 9, &mv_dir, 0).unwrap_err(),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(message().contains("desc.kind = 9"), "{}", message());
    for flags in [4, STDGEN_DIFFUSION_HALF | STDGEN_DIFFUSION_FLOAT32] {
        assert_eq!(
            load(ctx, STDGEN_DIFFUSION_MULTIVIEW, &mv_dir, flags).unwrap_err(),
            STDGEN_STATUS_INVALID_ARGUMENT
        );
        assert!(
            message().contains(&format!("desc.flags = {flags:#x}")),
            "{}",
            message()
        );
    }
    assert!(
        load(ctx, STDGEN_DIFFUSION_MULTIVIEW, &canon_dir, 0).is_err(),
        "a canonicalization folder loaded as multi-view"
    );
    // SAFETY: handles from the loads above, destroyed once; NULL is allowed.
    unsafe {
        stdgen_diffusion_destroy(canon);
        stdgen_diffusion_destroy(mv);
        stdgen_diffusion_destroy(std::ptr::null_mut());
        stdgen_model_destroy(model);
        stdgen_context_destroy(ctx);
    }
    let _ = std::fs::remove_dir_all(&d);
}
