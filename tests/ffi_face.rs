//! The face through the C ABI on a generated reference character (lavapipe, validation on): the gaze view
//! (available, two eyes, reason empty), each eye's numbers against the Rust result, `stdgen_gaze_offset`
//! (signs, saturation at the smaller eye's travel, both eyes' irises kept inside their openings), the iris
//! and brow/lash primitives and their textures; and the refusals: a result without textures says why,
//! unknown primitives, out-of-range eyes and non-finite angles are named errors with nothing written.

mod support;

use std::ffi::CStr;
use stdgen::ffi::*;
use support::ffi::{context, gaze, generate_face_character, message};

fn eye(r: *const stdgen_result, i: u32) -> Result<stdgen_eye_view, u32> {
    // SAFETY: as above.
    let mut e: stdgen_eye_view = unsafe { std::mem::zeroed() };
    e.struct_size = std::mem::size_of::<stdgen_eye_view>() as u32;
    // SAFETY: live result, writable view.
    match unsafe { stdgen_result_eye(r, i, &mut e) } {
        0 => Ok(e),
        s => Err(s),
    }
}

fn offset(r: *const stdgen_result, yaw: f32, pitch: f32) -> Result<[f32; 2], u32> {
    let mut o = [7.0f32; 2];
    // SAFETY: live result, two writable floats.
    match unsafe { stdgen_gaze_offset(r, yaw, pitch, o.as_mut_ptr()) } {
        0 => Ok(o),
        s => {
            assert_eq!(o, [7.0; 2], "written on failure");
            Err(s)
        }
    }
}

#[test]
fn gaze_contract_and_face_primitives_through_the_c_abi() {
    let ctx = context();
    let r = generate_face_character(ctx, 512);
    let g = gaze(r);
    // SAFETY: NUL-terminated, lives with the result.
    let reason = unsafe { CStr::from_ptr(g.reason) }.to_string_lossy();
    assert_eq!(g.available, 1, "no gaze contract: {reason}");
    assert_eq!(reason, "");
    assert_eq!(g.eye_count, 2);
    assert!(g.suggested_yaw_deg > 0.0 && g.suggested_pitch_deg > 0.0);
    let eyes = [eye(r, 0).unwrap(), eye(r, 1).unwrap()];
    // SAFETY: as above.
    let mut body: stdgen_layer_view = unsafe { std::mem::zeroed() };
    body.struct_size = std::mem::size_of::<stdgen_layer_view>() as u32;
    // SAFETY: live result, writable view.
    assert_eq!(
        unsafe { stdgen_result_layer(r, 0, &mut body) },
        0,
        "{}",
        message()
    );
    let (lo, hi) = (body.bounds_min, body.bounds_max);
    assert_ne!(
        eyes[0].image_right, eyes[1].image_right,
        "one eye on each side"
    );
    for e in &eyes {
        // The irises sit inside their openings, on the face chart's part of the atlas.
        for a in 0..2 {
            assert!((0.0..=1.0).contains(&e.iris_centre_uv[a]), "{e:?}");
            assert!(
                e.iris_semi_axes_uv[a] > 0.0 && e.iris_semi_axes_uv[a] < 0.05,
                "{e:?}"
            );
            assert!(
                (e.iris_centre_uv[a] - e.eye_centre_uv[a]).abs() < 0.05,
                "{e:?}"
            );
        }
        assert!(
            e.travel_left > 0.0 && e.travel_right > 0.0 && e.travel_up > 0.0,
            "{e:?}"
        );
        assert!(e.eye_centre.iter().all(|v| v.is_finite()), "{e:?}");
        // Eyes are in the head (the top eighth of the figure), in front of the body's axis.
        let h = (e.eye_centre[1] - lo[1]) / (hi[1] - lo[1]);
        assert!(
            h > 0.85 && h < 0.97 && e.eye_centre[2] > 0.0,
            "{e:?} at {h} of the height"
        );
    }
    // The character's left (+X) is the image's right; the image-right eye has the larger x.
    let (l, rt) = if eyes[0].image_right == 1 {
        (&eyes[1], &eyes[0])
    } else {
        (&eyes[0], &eyes[1])
    };
    assert!(rt.eye_centre[0] > l.eye_centre[0]);
    assert_eq!(offset(r, 0.0, 0.0).unwrap(), [0.0, 0.0]);
    // The offset is how far the iris picture moves (u right, v down): looking to the character's left
    // (+yaw) moves it to the image's right, looking up (+pitch) moves it up; the largest angle saturates
    // at the smaller eye's travel that way and larger angles change nothing.
    for (yaw, pitch) in [(90.0f32, 0.0f32), (-90.0, 0.0), (0.0, 90.0), (0.0, -90.0)] {
        let o = offset(r, yaw, pitch).unwrap();
        let o2 = offset(r, yaw * 3.0, pitch * 3.0).unwrap();
        assert_eq!(o, o2, "saturated at ({yaw}, {pitch})");
        let axis = if yaw != 0.0 { 0 } else { 1 };
        assert!(
            o[axis] != 0.0 && o[1 - axis] == 0.0,
            "({yaw}, {pitch}) -> {o:?}"
        );
        let sign = if axis == 0 {
            yaw.signum()
        } else {
            -pitch.signum()
        };
        assert_eq!(o[axis].signum(), sign, "({yaw}, {pitch}) -> {o:?}");
        // Within both eyes' travel that way.
        let limit = |e: &stdgen_eye_view| match (axis, o[axis] > 0.0) {
            (0, true) => e.travel_right,
            (0, false) => e.travel_left,
            (_, true) => e.travel_down,
            (_, false) => e.travel_up,
        };
        let lim = limit(&eyes[0]).min(limit(&eyes[1]));
        assert!(
            o[axis].abs() <= lim + 1e-6,
            "({yaw}, {pitch}) -> {o:?}, travel {lim}"
        );
        assert!(
            o[axis].abs() >= 0.5 * lim,
            "({yaw}, {pitch}) -> {o:?} uses under half of {lim}"
        );
    }
    // A small angle gives a smaller offset than the largest one, same sign.
    let small = offset(r, 5.0, 0.0).unwrap();
    let big = offset(r, 90.0, 0.0).unwrap();
    assert!(small[0].abs() < big[0].abs() && small[0] * big[0] > 0.0);
    // The primitives and their textures.
    for (which, kind, name) in [
        (STDGEN_FACE_PRIMITIVE_IRIS, STDGEN_TEXTURE_IRIS, "iris"),
        (
            STDGEN_FACE_PRIMITIVE_BROW_LASH,
            STDGEN_TEXTURE_BROW_LASH,
            "brow_lash",
        ),
    ] {
        // SAFETY: as above.
        let mut v: stdgen_layer_view = unsafe { std::mem::zeroed() };
        v.struct_size = std::mem::size_of::<stdgen_layer_view>() as u32;
        // SAFETY: live result, writable view.
        let st = unsafe { stdgen_result_face_primitive(r, which, &mut v) };
        assert_eq!(st, 0, "{}", message());
        // SAFETY: NUL-terminated name.
        assert_eq!(unsafe { CStr::from_ptr(v.name) }.to_str().unwrap(), name);
        assert!(v.vertex_count > 0 && v.index_count > 0 && v.index_count % 3 == 0);
        assert!(v.has_uvs == 1 && !v.uvs.is_null() && !v.weld.is_null());
        // SAFETY: index_count indices.
        let idx = unsafe { std::slice::from_raw_parts(v.indices, v.index_count as usize) };
        assert!(idx.iter().all(|&i| i < v.vertex_count));
        let tex = if kind == STDGEN_TEXTURE_IRIS {
            g.iris_texture
        } else {
            g.brow_lash_texture
        };
        assert_eq!(v.base_color_texture, tex);
        // SAFETY: as above.
        let mut t: stdgen_texture_view = unsafe { std::mem::zeroed() };
        t.struct_size = std::mem::size_of::<stdgen_texture_view>() as u32;
        // SAFETY: live result, writable view.
        assert_eq!(
            unsafe { stdgen_result_texture(r, tex, &mut t) },
            0,
            "{}",
            message()
        );
        assert_eq!((t.kind, t.width, t.height), (kind, 512, 512));
        assert_eq!(t.color_space, STDGEN_COLOR_SPACE_SRGB);
        // SAFETY: height * row_stride bytes.
        let px =
            unsafe { std::slice::from_raw_parts(t.pixels, (t.height * t.row_stride) as usize) };
        let opaque = px.chunks(4).filter(|p| p[3] > 0).count();
        assert!(
            opaque > 0 && opaque < px.len() / 4 / 10,
            "{name}: {opaque} texels with alpha"
        );
    }
    // Refusals, nothing written.
    // SAFETY: as above.
    let mut v: stdgen_layer_view = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_layer_view>() as u32;
    // SAFETY: live result, writable view.
    let st = unsafe { stdgen_result_face_primitive(r, 7, &mut v) };
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("face primitive 7"), "{}", message());
    assert_eq!(v.vertex_count, 0);
    assert_eq!(eye(r, 2).unwrap_err(), STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(
        message().contains("eye index 2 out of range"),
        "{}",
        message()
    );
    assert_eq!(
        offset(r, f32::NAN, 0.0).unwrap_err(),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(message().contains("yaw_deg = NaN"), "{}", message());
    // SAFETY: NULL out pointer is refused.
    let st = unsafe { stdgen_gaze_offset(r, 1.0, 0.0, std::ptr::null_mut()) };
    assert_eq!(st, STDGEN_STATUS_NULL_POINTER);
    // SAFETY: made above, destroyed once.
    unsafe { stdgen_result_destroy(r) };

    // Without textures: no gaze contract, and the reason says why.
    let r = generate_face_character(ctx, 0);
    let g = gaze(r);
    // SAFETY: NUL-terminated, lives with the result.
    let reason = unsafe { CStr::from_ptr(g.reason) }
        .to_string_lossy()
        .into_owned();
    assert_eq!((g.available, g.eye_count), (0, 0));
    assert!(reason.contains("no textures"), "{reason}");
    assert_eq!(g.iris_texture, STDGEN_NO_TEXTURE);
    assert_eq!(
        offset(r, 10.0, 0.0).unwrap_err(),
        STDGEN_STATUS_INVALID_ARGUMENT
    );
    assert!(message().contains("no gaze contract"), "{}", message());
    let st = unsafe { stdgen_result_face_primitive(r, STDGEN_FACE_PRIMITIVE_IRIS, &mut v) };
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(message().contains("no textures"), "{}", message());
    // SAFETY: made above, destroyed once each.
    unsafe {
        stdgen_result_destroy(r);
        stdgen_context_destroy(ctx);
    }
}
