//! The face's learned-model slot and the eye-mask texture through the C ABI, on one generated reference
//! character (lavapipe, validation on):
//! - `STDGEN_TEXTURE_EYE_MASK`: R8, linear, the body's size, 255 exactly at the iris centres' texels'
//!   openings, nothing outside the face crop;
//! - `stdgen_result_face_input`: crop size, crop-to-UV transform, crop alpha and class map agree;
//! - `stdgen_result_set_face_layers` with the decomposition's own three layers (cropped from the iris and
//!   brow/lash textures and the merged base colour): eye views identical (bound 1e-6 UV);
//! - bad layers (wrong size, stride too small, NULL pixels, fully transparent iris, translucent base
//!   skin): named errors, the gaze view, eye views and every texture byte-identical before and after;
//! - an iris layer drawn 3 texels to the image's right: iris centres move 3 texels right (+-0.75), right
//!   travel shrinks, left travel grows; views taken before the call still read the old bytes;
//! - a result without textures: `stdgen_result_face_input` says why;
//! - a result whose face had no eyes (the generated character with its classical outcome replaced by
//!   "no eyes", as when bangs hide them): gaze unavailable, face input still there; after the layers are
//!   set the gaze contract is available with two eyes and the iris, brow/lash and eye-mask textures join
//!   the texture list.

mod support;

use std::ffi::CStr;
use stdgen::ffi::*;
use support::ffi::{context, gaze, generate_face_character, message};

fn eyes(r: *const stdgen_result) -> Vec<stdgen_eye_view> {
    let g = gaze(r);
    (0..g.eye_count)
        .map(|i| {
            // SAFETY: as above.
            let mut e: stdgen_eye_view = unsafe { std::mem::zeroed() };
            e.struct_size = std::mem::size_of::<stdgen_eye_view>() as u32;
            // SAFETY: live result, writable view.
            assert_eq!(
                unsafe { stdgen_result_eye(r, i, &mut e) },
                0,
                "{}",
                message()
            );
            e
        })
        .collect()
}

/// Texture `i`: its view and a copy of its bytes.
fn texture(r: *const stdgen_result, i: u32) -> (stdgen_texture_view, Vec<u8>) {
    // SAFETY: as above.
    let mut t: stdgen_texture_view = unsafe { std::mem::zeroed() };
    t.struct_size = std::mem::size_of::<stdgen_texture_view>() as u32;
    // SAFETY: live result, writable view.
    assert_eq!(
        unsafe { stdgen_result_texture(r, i, &mut t) },
        0,
        "{}",
        message()
    );
    // SAFETY: height * row_stride bytes, valid while the result lives.
    let px = unsafe { std::slice::from_raw_parts(t.pixels, (t.height * t.row_stride) as usize) };
    (t, px.to_vec())
}

fn textures(r: *const stdgen_result) -> Vec<(stdgen_texture_view, Vec<u8>)> {
    let mut n = 0u32;
    // SAFETY: live result, writable count.
    assert_eq!(unsafe { stdgen_result_texture_count(r, &mut n) }, 0);
    (0..n).map(|i| texture(r, i)).collect()
}

fn find(r: *const stdgen_result, kind: u32) -> (stdgen_texture_view, Vec<u8>) {
    textures(r)
        .into_iter()
        .find(|(t, _)| t.kind == kind)
        .unwrap_or_else(|| panic!("no texture of kind {kind}"))
}

fn face_input(r: *const stdgen_result) -> Result<stdgen_face_input, u32> {
    // SAFETY: as above.
    let mut v: stdgen_face_input = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_face_input>() as u32;
    // SAFETY: live result, writable view.
    match unsafe { stdgen_result_face_input(r, &mut v) } {
        0 => Ok(v),
        s => {
            assert_eq!(v.width, 0, "written on failure");
            Err(s)
        }
    }
}

/// The crop `[x0, y0, w, h]` of an RGBA8 texture.
fn crop(t: &(stdgen_texture_view, Vec<u8>), fi: &stdgen_face_input) -> Vec<u8> {
    let (x0, y0, w, h) = (
        fi.crop_x as usize,
        fi.crop_y as usize,
        fi.width as usize,
        fi.height as usize,
    );
    let s = t.0.row_stride as usize;
    let mut out = Vec::with_capacity(4 * w * h);
    for y in y0..y0 + h {
        out.extend_from_slice(&t.1[y * s + 4 * x0..y * s + 4 * (x0 + w)]);
    }
    out
}

fn image(px: &[u8], w: u32, h: u32) -> stdgen_image {
    stdgen_image {
        struct_size: std::mem::size_of::<stdgen_image>() as u32,
        format: STDGEN_PIXEL_RGBA8,
        pixels: px.as_ptr(),
        width: w,
        height: h,
        row_stride: 4 * w,
        reserved: 0,
    }
}

/// `stdgen_result_set_face_layers` with the three images.
fn set(
    r: *const stdgen_result,
    brow_lash: &stdgen_image,
    base_skin: &stdgen_image,
    iris: &stdgen_image,
) -> u32 {
    let d = stdgen_face_layers_desc {
        struct_size: std::mem::size_of::<stdgen_face_layers_desc>() as u32,
        reserved: 0,
        brow_lash,
        base_skin,
        iris,
    };
    // SAFETY: live result; the images point at buffers of height * row_stride bytes.
    unsafe { stdgen_result_set_face_layers(r, &d) }
}

fn same_eyes(a: &[stdgen_eye_view], b: &[stdgen_eye_view], tol: f32) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        let fx = [
            x.iris_centre_uv[0],
            x.iris_centre_uv[1],
            x.iris_semi_axes_uv[0],
            x.iris_semi_axes_uv[1],
            x.eye_centre_uv[0],
            x.eye_centre_uv[1],
            x.travel_left,
            x.travel_right,
            x.travel_up,
            x.travel_down,
        ];
        let fy = [
            y.iris_centre_uv[0],
            y.iris_centre_uv[1],
            y.iris_semi_axes_uv[0],
            y.iris_semi_axes_uv[1],
            y.eye_centre_uv[0],
            y.eye_centre_uv[1],
            y.travel_left,
            y.travel_right,
            y.travel_up,
            y.travel_down,
        ];
        for (p, q) in fx.iter().zip(&fy) {
            assert!((p - q).abs() <= tol, "{x:?}\n{y:?}");
        }
        assert_eq!(x.image_right, y.image_right);
    }
}

#[test]
fn ffi_face_slot_eye_mask_face_input_and_set_face_layers() {
    let ctx = context();
    let r = generate_face_character(ctx, 512);
    let g = gaze(r);
    assert_eq!(g.available, 1);
    let before_eyes = eyes(r);

    // The eye-opening mask texture.
    let mask = find(r, STDGEN_TEXTURE_EYE_MASK);
    assert_eq!(
        (
            mask.0.format,
            mask.0.color_space,
            mask.0.width,
            mask.0.height,
            mask.0.row_stride
        ),
        (
            STDGEN_TEXTURE_FORMAT_R8,
            STDGEN_COLOR_SPACE_LINEAR,
            512,
            512,
            512
        )
    );
    assert!(mask.1.iter().all(|&m| m == 0 || m == 255));
    let fi = face_input(r).unwrap();
    let inside = mask.1.iter().filter(|&&m| m == 255).count();
    assert!(
        inside > 20 && inside < (fi.width * fi.height) as usize / 4,
        "{inside} mask texels"
    );
    for (i, &m) in mask.1.iter().enumerate() {
        let (x, y) = ((i % 512) as u32, (i / 512) as u32);
        let in_crop = x >= fi.crop_x
            && x < fi.crop_x + fi.width
            && y >= fi.crop_y
            && y < fi.crop_y + fi.height;
        assert!(in_crop || m == 0, "mask texel ({x}, {y}) outside the crop");
    }
    for e in &before_eyes {
        let t = |uv: f32| (uv * 512.0).floor() as usize;
        assert_eq!(
            mask.1[t(e.iris_centre_uv[1]) * 512 + t(e.iris_centre_uv[0])],
            255,
            "iris centre outside the eye mask: {e:?}"
        );
    }

    // The face input: the crop, its class map and the crop-to-UV transform.
    assert_eq!(fi.texture_size, 512);
    assert_eq!(
        (fi.crop_row_stride, fi.classes_row_stride),
        (4 * fi.width, fi.width)
    );
    assert_eq!(fi.eyes_found, 1);
    let m = fi.crop_to_uv;
    let uv = |x: f32, y: f32| [m[0] * x + m[1] * y + m[2], m[3] * x + m[4] * y + m[5]];
    let c = uv(0.5, 0.5);
    assert!((c[0] - (fi.crop_x as f32 + 0.5) / 512.0).abs() < 1e-6);
    assert!((c[1] - (fi.crop_y as f32 + 0.5) / 512.0).abs() < 1e-6);
    let n = (fi.width * fi.height) as usize;
    // SAFETY: borrowed views of the stated sizes, valid while the result lives.
    let (crop_px, classes) = unsafe {
        (
            std::slice::from_raw_parts(fi.crop, 4 * n).to_vec(),
            std::slice::from_raw_parts(fi.classes, n).to_vec(),
        )
    };
    let faces = classes.iter().filter(|&&c| c == 1).count();
    assert!(faces > n / 10, "{faces} face-skin pixels of {n}");
    for p in 0..n {
        assert_eq!(crop_px[4 * p + 3] == 255, classes[p] != 255, "pixel {p}");
    }

    // The decomposition's own layers, fed back.
    let brow_lash = crop(&find(r, STDGEN_TEXTURE_BROW_LASH), &fi);
    let iris = crop(&find(r, STDGEN_TEXTURE_IRIS), &fi);
    let base_skin = crop(&find(r, STDGEN_TEXTURE_BASE_COLOR), &fi);
    let (w, h) = (fi.width, fi.height);
    let all_before = textures(r);

    // Bad input: named errors, nothing changes.
    let unchanged = |what: &str| {
        same_eyes(&before_eyes, &eyes(r), 0.0);
        let now = textures(r);
        assert_eq!(now.len(), all_before.len(), "{what}: texture count changed");
        for ((a, pa), (b, pb)) in all_before.iter().zip(&now) {
            assert_eq!((a.kind, a.pixels), (b.kind, b.pixels), "{what}");
            assert!(pa == pb, "{what}: texture {} changed", a.kind);
        }
        assert_eq!(gaze(r).reason, g.reason, "{what}");
    };
    let small = image(&iris, w - 1, h);
    assert_eq!(
        set(
            r,
            &image(&brow_lash, w, h),
            &image(&base_skin, w, h),
            &small
        ),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(
        message().contains("desc.iris") && message().contains(&format!("{}x{h}", w - 1)),
        "{}",
        message()
    );
    unchanged("wrong size");
    let mut stride = image(&base_skin, w, h);
    stride.row_stride = 4 * w - 1;
    assert_eq!(
        set(r, &image(&brow_lash, w, h), &stride, &image(&iris, w, h)),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(
        message().contains(&format!("desc.base_skin.row_stride = {}", 4 * w - 1)),
        "{}",
        message()
    );
    unchanged("stride");
    let mut null = image(&brow_lash, w, h);
    null.pixels = std::ptr::null();
    assert_eq!(
        set(r, &null, &image(&base_skin, w, h), &image(&iris, w, h)),
        STDGEN_STATUS_NULL_POINTER
    );
    assert!(message().contains("desc.brow_lash.pixels"), "{}", message());
    unchanged("null pixels");
    let clear = vec![0u8; iris.len()];
    assert_eq!(
        set(
            r,
            &image(&brow_lash, w, h),
            &image(&base_skin, w, h),
            &image(&clear, w, h)
        ),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(message().contains("iris: no opaque pixel"), "{}", message());
    unchanged("transparent iris");
    let mut translucent = base_skin.clone();
    // A face-region pixel: the first eye's centre.
    let e = &before_eyes[0];
    let (px, py) = (
        (e.eye_centre_uv[0] * 512.0) as u32 - fi.crop_x,
        (e.eye_centre_uv[1] * 512.0) as u32 - fi.crop_y,
    );
    let p = (py * w + px) as usize;
    translucent[4 * p + 3] = 77;
    assert_eq!(
        set(
            r,
            &image(&brow_lash, w, h),
            &image(&translucent, w, h),
            &image(&iris, w, h)
        ),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(
        message().contains("base_skin") && message().contains(&format!("({px}, {py}): alpha 77")),
        "{}",
        message()
    );
    unchanged("translucent base skin");

    // Round trip: the same gaze contract back (bound 1e-6 UV).
    assert_eq!(
        set(
            r,
            &image(&brow_lash, w, h),
            &image(&base_skin, w, h),
            &image(&iris, w, h)
        ),
        0,
        "{}",
        message()
    );
    same_eyes(&before_eyes, &eyes(r), 1e-6);

    // An iris layer drawn 3 texels to the image's right.
    let old_iris = find(r, STDGEN_TEXTURE_IRIS);
    let mut moved = vec![0u8; iris.len()];
    for y in 0..h as usize {
        for x in 3..w as usize {
            let (p, q) = (y * w as usize + x, y * w as usize + x - 3);
            moved[4 * p..4 * p + 4].copy_from_slice(&iris[4 * q..4 * q + 4]);
        }
    }
    assert_eq!(
        set(
            r,
            &image(&brow_lash, w, h),
            &image(&base_skin, w, h),
            &image(&moved, w, h)
        ),
        0,
        "{}",
        message()
    );
    let after = eyes(r);
    let texel = 1.0 / 512.0;
    for (a, b) in before_eyes.iter().zip(&after) {
        let d = (b.iris_centre_uv[0] - a.iris_centre_uv[0]) / texel;
        eprintln!(
            "iris moved 3 texels: centre moved {d:.3} texels; travel right {} -> {}, left {} -> {} texels",
            a.travel_right / texel,
            b.travel_right / texel,
            a.travel_left / texel,
            b.travel_left / texel
        );
        assert!(
            (d - 3.0).abs() < 0.75,
            "iris centre moved {d} texels: {a:?} -> {b:?}"
        );
        assert!(
            b.travel_right < a.travel_right && b.travel_left > a.travel_left,
            "{a:?} -> {b:?}"
        );
    }
    // The view taken before still reads the old iris; a new one reads the moved iris.
    // SAFETY: superseded textures stay alive until the result is destroyed.
    let old_now = unsafe { std::slice::from_raw_parts(old_iris.0.pixels, old_iris.1.len()) };
    assert!(old_now == old_iris.1.as_slice(), "an old view changed");
    let new_iris = find(r, STDGEN_TEXTURE_IRIS);
    assert_ne!(new_iris.0.pixels, old_iris.0.pixels);
    assert_eq!(crop(&new_iris, &fi), moved);
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_result_destroy(r) };

    // Without textures: no face input, and the message says why.
    let r = generate_face_character(ctx, 0);
    assert_eq!(face_input(r).unwrap_err(), STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("no textures"), "{}", message());
    // SAFETY: made above, destroyed once each.
    unsafe {
        stdgen_result_destroy(r);
        stdgen_context_destroy(ctx);
    }
}

#[test]
fn ffi_face_slot_unavailable_face_becomes_available() {
    support::gpu::with_gpu(|gpu| {
        use stdgen::field::Layer;
        use stdgen::pipeline::bake::TextureOptions;
        use stdgen::pipeline::{self, GenerateOptions, TriangleBudget};
        let opts = GenerateOptions {
            grid: [64, 64, 96],
            layers: vec![Layer::Body],
            triangles: TriangleBudget {
                per_level: [8000; 5],
            },
            textures: Some(TextureOptions {
                size: 512,
                gutter: 8,
            }),
            ..Default::default()
        };
        let mut c = pipeline::generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        let f = c.face.as_mut().expect("a face");
        let [x0, y0, w, h] = f.crop.map(|v| v as usize);
        let crop_of = |img: &stdgen::pipeline::bake::Image| -> Vec<u8> {
            let mut out = Vec::new();
            for y in y0..y0 + h {
                let k = 4 * (y * img.width as usize + x0);
                out.extend_from_slice(&img.rgba[k..k + 4 * w]);
            }
            out
        };
        let iris = crop_of(&f.iris.as_ref().unwrap().image);
        let brow_lash = crop_of(&f.brow_lash.as_ref().unwrap().image);
        let base_skin = crop_of(&c.layers[0].textures.as_ref().unwrap().base_color);
        // The classical path finding no eyes.
        let f = c.face.as_mut().unwrap();
        f.outcome = stdgen::face::FaceOutcome::Unavailable(
            stdgen::face::Unavailable::EyesHidden,
            "test: eyes hidden".into(),
        );
        (f.iris, f.brow_lash, f.eye_mask) = (None, None, None);
        let r = stdgen_result::new_handle(c);
        let g = gaze(r);
        assert_eq!((g.available, g.eye_count), (0, 0));
        let fi = face_input(r).unwrap();
        assert_eq!(
            (fi.eyes_found, fi.width as usize, fi.height as usize),
            (0, w, h)
        );
        let before = textures(r).len();
        let (w, h) = (w as u32, h as u32);
        assert_eq!(
            set(
                r,
                &image(&brow_lash, w, h),
                &image(&base_skin, w, h),
                &image(&iris, w, h)
            ),
            0,
            "{}",
            message()
        );
        let g = gaze(r);
        // SAFETY: NUL-terminated, lives with the result.
        let reason = unsafe { CStr::from_ptr(g.reason) }.to_string_lossy();
        assert_eq!((g.available, g.eye_count, reason.as_ref()), (1, 2, ""));
        let after = textures(r);
        assert_eq!(after.len(), before + 3);
        let kinds: Vec<u32> = after[before..].iter().map(|t| t.0.kind).collect();
        assert_eq!(
            kinds,
            [
                STDGEN_TEXTURE_IRIS,
                STDGEN_TEXTURE_BROW_LASH,
                STDGEN_TEXTURE_EYE_MASK
            ]
        );
        assert_eq!(after[before].0.pixels, {
            let i = g.iris_texture;
            texture(r, i).0.pixels
        });
        assert_eq!(face_input(r).unwrap().eyes_found, 1);
        for e in eyes(r) {
            assert!(e.travel_left > 0.0 && e.travel_right > 0.0, "{e:?}");
            assert!(e.eye_centre.iter().all(|v| v.is_finite()), "{e:?}");
        }
        // SAFETY: made above, destroyed once.
        unsafe { stdgen_result_destroy(r) };
    });
}
