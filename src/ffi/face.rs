//! The face of a result through the C ABI: the gaze contract (`stdgen_result_gaze`, `stdgen_result_eye`,
//! `stdgen_gaze_offset`) and the iris and brow/lash overlay primitives (`stdgen_result_face_primitive`).
//! Their textures are in the result's texture list (`STDGEN_TEXTURE_IRIS`, `STDGEN_TEXTURE_BROW_LASH`).

use super::result::{texture_index_in, FaceState};
use super::{
    abi_struct, boundary, handle, out_size, stdgen_layer_view, stdgen_result, stdgen_status,
    write_out, Failure, STDGEN_EYE_VIEW_SIZE_V2, STDGEN_FACE_INPUT_SIZE_V2,
    STDGEN_FACE_LAYERS_DESC_SIZE_V2, STDGEN_GAZE_VIEW_SIZE_V2, STDGEN_LAYER_BODY,
    STDGEN_STATUS_INVALID_ARGUMENT, STDGEN_STATUS_NULL_POINTER,
};
use crate::face::{EyeGaze, FaceOutcome};
use std::ffi::c_char;

/// `stdgen_result_face_primitive`: the iris patch (its own material; move its UVs by
/// `stdgen_gaze_offset` to move the irises).
pub const STDGEN_FACE_PRIMITIVE_IRIS: u32 = 1;
/// `stdgen_result_face_primitive`: the brow/lash overlay (alpha-blended over the body).
pub const STDGEN_FACE_PRIMITIVE_BROW_LASH: u32 = 2;

/// The gaze contract of a result (`stdgen_result_gaze`).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_gaze_view {
    /// Set by the caller to `sizeof(stdgen_gaze_view)` (at least `STDGEN_GAZE_VIEW_SIZE_V2`) before the
    /// call; stdgen sets it to the number of bytes it filled.
    pub struct_size: u32,
    /// 1 when eyes were found (iris and brow/lash primitives and textures exist), 0 otherwise.
    pub available: u32,
    /// NUL-terminated reason when `available` is 0 (no textures, no face chart, closed or hidden eyes, ...),
    /// an empty string otherwise; valid while the result lives.
    pub reason: *const c_char,
    /// Number of eyes (`stdgen_result_eye` index range); 0 when not available.
    pub eye_count: u32,
    /// Suggested largest look angles, degrees (yaw left/right, pitch up/down).
    pub suggested_yaw_deg: f32,
    pub suggested_pitch_deg: f32,
    /// Index of the iris texture in `stdgen_result_texture` order (`STDGEN_NO_TEXTURE` when not available).
    pub iris_texture: u32,
    /// Index of the brow/lash texture (`STDGEN_NO_TEXTURE` when not available).
    pub brow_lash_texture: u32,
    /// Reserved, 0.
    pub reserved: u32,
}
abi_struct!(stdgen_gaze_view, STDGEN_GAZE_VIEW_SIZE_V2, reserved: u32);

/// One eye of the gaze contract (`stdgen_result_eye`). UV numbers are in the body layer's UV space
/// (glTF's: v down); sampling the iris texture at `uv + offset` moves the picture by `-offset`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_eye_view {
    /// Set by the caller to `sizeof(stdgen_eye_view)` (at least `STDGEN_EYE_VIEW_SIZE_V2`) before the call;
    /// stdgen sets it to the number of bytes it filled.
    pub struct_size: u32,
    /// 1 for the eye on the image's right in the front view (the character's left, +X), 0 for the other.
    pub image_right: u32,
    /// Eye centre in the output frame (glTF: +Y up, facing +Z, metres).
    pub eye_centre: [f32; 3],
    /// Eye-opening centre, body UV.
    pub eye_centre_uv: [f32; 2],
    /// Fitted iris ellipse: centre and semi-axes, body UV.
    pub iris_centre_uv: [f32; 2],
    pub iris_semi_axes_uv: [f32; 2],
    /// The largest iris offsets (UV, >= 0) towards the image's left, right, up and down that keep every
    /// iris texel inside the eye opening.
    pub travel_left: f32,
    pub travel_right: f32,
    pub travel_up: f32,
    pub travel_down: f32,
    /// VRM-style range maps `(input max degrees, output scale in UV)`: horizontal outer, horizontal inner,
    /// vertical up, vertical down.
    pub range_horizontal_outer: [f32; 2],
    pub range_horizontal_inner: [f32; 2],
    pub range_vertical_up: [f32; 2],
    pub range_vertical_down: [f32; 2],
}
abi_struct!(stdgen_eye_view, STDGEN_EYE_VIEW_SIZE_V2, range_vertical_down: [f32; 2]);

/// The eyes of `r` in face state `state`, or why there are none.
fn eyes<'a>(r: &'a stdgen_result, state: &'a FaceState) -> Result<&'a [EyeGaze], String> {
    match r.face(state) {
        None => Err(if r.character.layers.iter().any(|l| l.textures.is_some()) {
            "no face chart (the body layer was not generated, or face layers were turned off)"
                .into()
        } else {
            "the result has no textures (set stdgen_generate_desc.texture_size)".into()
        }),
        Some(f) => match &f.outcome {
            FaceOutcome::Layers(l) => Ok(&l.gaze.eyes),
            FaceOutcome::Unavailable(reason, msg) => Err(format!("{reason:?}: {msg}")),
        },
    }
}

/// Fills `*view` with the gaze contract of `result`. A result without eyes (no textures, no face chart,
/// closed or hidden eyes) is not an error: `available = 0` and `reason` says why.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_gaze(
    result: *const stdgen_result,
    view: *mut stdgen_gaze_view,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *view.
        let n = unsafe { out_size(view, "view") }?;
        let body = r.body_index();
        let state = r.face_state();
        let (available, count) = match eyes(r, &state) {
            Ok(e) => (1, e.len() as u32),
            Err(_) => (0, 0),
        };
        let v = stdgen_gaze_view {
            struct_size: 0,
            available,
            reason: state.reason.as_ptr(),
            eye_count: count,
            suggested_yaw_deg: crate::face::gaze::SUGGESTED_YAW_DEG,
            suggested_pitch_deg: crate::face::gaze::SUGGESTED_PITCH_DEG,
            iris_texture: texture_index_in(&state, body, super::STDGEN_TEXTURE_IRIS),
            brow_lash_texture: texture_index_in(&state, body, super::STDGEN_TEXTURE_BROW_LASH),
            reserved: 0,
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}

/// Fills `*view` with eye `index` (0 up to `stdgen_gaze_view.eye_count`) of `result`'s gaze contract.
/// Nothing is written on failure.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (no gaze contract: the message gives the
/// reason; index out of range), INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_eye(
    result: *const stdgen_result,
    index: u32,
    view: *mut stdgen_eye_view,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *view.
        let n = unsafe { out_size(view, "view") }?;
        let state = r.face_state();
        let eyes = eyes(r, &state).map_err(|m| {
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!("the result has no gaze contract: {m}"),
            )
        })?;
        let e = eyes.get(index as usize).ok_or_else(|| {
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!(
                    "eye index {index} out of range (the result has {} eyes)",
                    eyes.len()
                ),
            )
        })?;
        let size = r.face(&state).map_or(1.0, |f| f.texture_size.max(1) as f32);
        let centre = r
            .face(&state)
            .and_then(|f| f.eye_centres.get(index as usize).copied())
            .unwrap_or([f32::NAN; 3]);
        let map = |m: &crate::face::gaze::RangeMap| [m.input_max_deg, m.output_scale];
        let v = stdgen_eye_view {
            struct_size: 0,
            image_right: e.image_right as u32,
            eye_centre: centre,
            eye_centre_uv: e.eye_centre_uv,
            iris_centre_uv: e.iris_centre_uv,
            iris_semi_axes_uv: e.iris_semi_axes_uv,
            travel_left: e.travel_px.left as f32 / size,
            travel_right: e.travel_px.right as f32 / size,
            travel_up: e.travel_px.up as f32 / size,
            travel_down: e.travel_px.down as f32 / size,
            range_horizontal_outer: map(&e.horizontal_outer),
            range_horizontal_inner: map(&e.horizontal_inner),
            range_vertical_up: map(&e.vertical_up),
            range_vertical_down: map(&e.vertical_down),
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}

/// How far the iris picture moves, in body UV (u right, v down), when the character looks `yaw_deg` to its
/// left (> 0: towards +X, the image's right) and `pitch_deg` up (> 0), through each eye's VRM-style range
/// maps. Draw the iris primitive sampling its texture (clamped to edge) at `uv - offset` (as
/// `snippets/gaze/` do), or set `KHR_texture_transform.offset` / a material's UV offset to `-offset`. One
/// primitive carries both irises, so the offset is the smaller of the two eyes' on each axis: at any angle
/// no iris texel leaves its eye opening. Writes two floats to `out_uv_offset`; nothing on failure.
///
/// Statuses: OK, NULL_POINTER, INVALID_ARGUMENT (no gaze contract: the message gives the reason; a NaN
/// or infinite angle), INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_gaze_offset(
    result: *const stdgen_result,
    yaw_deg: f32,
    pitch_deg: f32,
    out_uv_offset: *mut f32,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        if out_uv_offset.is_null() {
            return Err(Failure(
                STDGEN_STATUS_NULL_POINTER,
                "out_uv_offset is NULL".into(),
            ));
        }
        if !yaw_deg.is_finite() || !pitch_deg.is_finite() {
            return Err(Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!(
                    "gaze angles must be finite (yaw_deg = {yaw_deg}, pitch_deg = {pitch_deg})"
                ),
            ));
        }
        let state = r.face_state();
        let eyes = eyes(r, &state).map_err(|m| {
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!("the result has no gaze contract: {m}"),
            )
        })?;
        let off = gaze_offset(eyes, yaw_deg, pitch_deg);
        // SAFETY: out_uv_offset points at two writable floats per the header.
        unsafe {
            *out_uv_offset = off[0];
            *out_uv_offset.add(1) = off[1];
        }
        Ok(())
    })
}

/// The common offset of every eye's iris: per axis the one of smallest magnitude (the eyes' offsets share
/// their sign, each eye's own map keeps its iris inside its opening).
pub fn gaze_offset(eyes: &[EyeGaze], yaw_deg: f32, pitch_deg: f32) -> [f32; 2] {
    let mut out: Option<[f32; 2]> = None;
    for e in eyes {
        let o = e.gaze_offset(yaw_deg, pitch_deg);
        out = Some(match out {
            None => o,
            Some(p) => [0, 1].map(|a| if o[a].abs() < p[a].abs() { o[a] } else { p[a] }),
        });
    }
    out.unwrap_or([0.0, 0.0])
}

/// Fills `*view` (a layer view) with the face primitive `which` (`STDGEN_FACE_PRIMITIVE_IRIS` or
/// `STDGEN_FACE_PRIMITIVE_BROW_LASH`): face-chart triangles of the body lifted along their normals, with
/// the body's UVs; `base_color_texture` is its texture (`STDGEN_TEXTURE_IRIS` / `STDGEN_TEXTURE_BROW_LASH`),
/// `weld` maps each vertex to the body render vertex it was copied from. Draw it after the body with
/// alpha (mask for the iris, blend for brow/lash). Nothing is written on failure.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (`which` unknown; no such primitive: the
/// message gives the reason), INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_face_primitive(
    result: *const stdgen_result,
    which: u32,
    view: *mut stdgen_layer_view,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *view.
        let n = unsafe { out_size(view, "view") }?;
        let (kind, name) = match which {
            STDGEN_FACE_PRIMITIVE_IRIS => (super::STDGEN_TEXTURE_IRIS, 0),
            STDGEN_FACE_PRIMITIVE_BROW_LASH => (super::STDGEN_TEXTURE_BROW_LASH, 1),
            w => {
                let m = format!(
                    "face primitive {w} is not STDGEN_FACE_PRIMITIVE_IRIS (1) or _BROW_LASH (2)"
                );
                return Err(Failure(STDGEN_STATUS_INVALID_ARGUMENT, m));
            }
        };
        let state = r.face_state();
        let prim = r.face_primitive(&state, which).ok_or_else(|| {
            let why = eyes(r, &state)
                .err()
                .unwrap_or_else(|| "no such primitive".into());
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!("the result has no face primitive {which}: {why}"),
            )
        })?;
        let m = &prim.mesh;
        let (lo, hi) = m.bounds();
        let v = stdgen_layer_view {
            struct_size: 0,
            semantic: STDGEN_LAYER_BODY,
            name: r.face_names[name].as_ptr(),
            vertex_count: m.positions.len() as u32,
            index_count: m.indices.len() as u32,
            positions: m.positions.as_ptr() as *const f32,
            normals: m.normals.as_ptr() as *const f32,
            colors: m.colors.as_ptr() as *const f32,
            indices: m.indices.as_ptr(),
            bounds_min: lo,
            bounds_max: hi,
            empty: m.indices.is_empty() as u32,
            has_uvs: 1,
            uvs: m.uvs.as_ptr() as *const f32,
            tangents: std::ptr::null(),
            weld: if m.weld.len() == m.positions.len() {
                m.weld.as_ptr()
            } else {
                std::ptr::null()
            },
            has_textures: 1,
            base_color_texture: texture_index_in(&state, r.body_index(), kind),
            normal_texture: super::STDGEN_NO_TEXTURE,
            reserved: 0,
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}

/// What a face decomposition works from (`stdgen_result_face_input`): the canonical front crop of the
/// body layer's face chart, its class map and where the crop lies in the body's UV space, so an external
/// model's layers (`stdgen_result_set_face_layers`) map onto the body. Pointers are borrowed, valid until
/// the result is destroyed.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_face_input {
    /// Set by the caller to `sizeof(stdgen_face_input)` (at least `STDGEN_FACE_INPUT_SIZE_V2`) before the
    /// call; stdgen sets it to the number of bytes it filled.
    pub struct_size: u32,
    /// Crop width and height in pixels (the size every layer given to `stdgen_result_set_face_layers` must
    /// have).
    pub width: u32,
    pub height: u32,
    /// Bytes between the starts of two rows of `crop` (`4 * width`).
    pub crop_row_stride: u32,
    /// The crop: RGBA8, sRGB, straight alpha, top row first; alpha 255 where a face-chart triangle covers
    /// the pixel's centre, 0 (and black) elsewhere. The body's baked base colour before any face layer was
    /// merged.
    pub crop: *const u8,
    /// Bytes between the starts of two rows of `classes` (`width`).
    pub classes_row_stride: u32,
    /// The crop's left column in texels of the body layer's textures.
    pub crop_x: u32,
    /// The class map: one byte a pixel, the field's semantic classes (0 hair, 1 face skin, 2 body skin,
    /// 3 cloth), 255 where no face-chart triangle covers the pixel.
    pub classes: *const u8,
    /// The crop's top row in texels of the body layer's textures.
    pub crop_y: u32,
    /// Edge of the body layer's square textures, texels.
    pub texture_size: u32,
    /// Crop to body UV, row-major 2x3: `u = m[0] x + m[1] y + m[2]`, `v = m[3] x + m[4] y + m[5]` for
    /// continuous crop pixel coordinates (pixel `(i, j)` covers `[i, i + 1) x [j, j + 1)`; its centre
    /// `(i + 0.5, j + 0.5)` maps to the centre of the body texel it was cropped from). UV as glTF's: v down.
    pub crop_to_uv: [f32; 6],
    /// 1 when the result's current face layers found two eyes (classically or set from outside), else 0.
    pub eyes_found: u32,
    /// Zero.
    pub reserved: u32,
}
abi_struct!(stdgen_face_input, STDGEN_FACE_INPUT_SIZE_V2, reserved: u32);

/// Three face layers from an external model (`stdgen_result_set_face_layers`), in StdGEN++'s frame order.
/// Each is an RGBA8 `stdgen_image` (straight alpha, sRGB) exactly `stdgen_face_input.width x height`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_face_layers_desc {
    /// `sizeof(stdgen_face_layers_desc)`; at least `STDGEN_FACE_LAYERS_DESC_SIZE_V2`.
    pub struct_size: u32,
    /// Zero.
    pub reserved: u32,
    /// Brows and lash lines, transparent elsewhere.
    pub brow_lash: *const super::stdgen_image,
    /// Face skin with clean eye whites (the eye white also under the iris): alpha 255 over the whole face
    /// region (the crop's class-1 pixels).
    pub base_skin: *const super::stdgen_image,
    /// Iris, pupil and highlights, one opaque (alpha >= 128) region per eye, transparent elsewhere.
    pub iris: *const super::stdgen_image,
}
abi_struct!(
    stdgen_face_layers_desc,
    STDGEN_FACE_LAYERS_DESC_SIZE_V2,
    iris: *const super::stdgen_image
);

/// The result's face, or why it has none (no textures, no face chart).
fn face_of<'a>(
    r: &'a stdgen_result,
    state: &'a FaceState,
) -> Result<&'a crate::pipeline::face::FaceResult, Failure> {
    r.face(state).ok_or_else(|| {
        let why = if r.character.layers.iter().any(|l| l.textures.is_some()) {
            "no face chart (the body layer was not generated, or face layers were turned off)"
        } else {
            "the result has no textures (set stdgen_generate_desc.texture_size)"
        };
        Failure(
            STDGEN_STATUS_INVALID_ARGUMENT,
            format!("the result has no face input: {why}"),
        )
    })
}

/// Fills `*view` with what the face decomposition worked from: the front crop of the body's face chart
/// (RGBA8 sRGB), its class map (R8), its size and its crop-to-UV transform, for an external model whose
/// layers `stdgen_result_set_face_layers` then applies. Available whenever the result has a face chart,
/// also when no eyes were found. Nothing is written on failure.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (no face chart: the message says why: no
/// textures, no body layer, face layers off), INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_face_input(
    result: *const stdgen_result,
    view: *mut stdgen_face_input,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *view.
        let n = unsafe { out_size(view, "view") }?;
        let state = r.face_state();
        let f = face_of(r, &state)?;
        let v = stdgen_face_input {
            struct_size: 0,
            width: f.crop[2],
            height: f.crop[3],
            crop_row_stride: 4 * f.crop[2],
            crop: f.input.rgba.as_ptr(),
            classes_row_stride: f.crop[2],
            crop_x: f.crop[0],
            classes: f.input.classes.as_ptr(),
            crop_y: f.crop[1],
            texture_size: f.texture_size,
            crop_to_uv: f.crop_to_uv_affine(),
            eyes_found: f.layers().is_some() as u32,
            reserved: 0,
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}

/// Reads one layer image of `stdgen_face_layers_desc` as tightly packed RGBA8 of `w x h`.
///
/// # Safety
/// `p` is NULL or a valid `stdgen_image` whose `pixels` hold `height * row_stride` bytes.
unsafe fn layer_image(
    p: *const super::stdgen_image,
    what: &str,
    w: u32,
    h: u32,
) -> Result<Vec<u8>, Failure> {
    // SAFETY: per the function's contract.
    let v = unsafe { super::read_desc(p, what) }?;
    let invalid = |m: String| Failure(STDGEN_STATUS_INVALID_ARGUMENT, m);
    if v.format != super::STDGEN_PIXEL_RGBA8 {
        return Err(invalid(format!(
            "{what}.format = {} is not STDGEN_PIXEL_RGBA8 (1): face layers need alpha",
            v.format
        )));
    }
    if v.width != w || v.height != h {
        return Err(invalid(format!(
            "{what} is {}x{} pixels; face layers must be the face input's {w}x{h}",
            v.width, v.height
        )));
    }
    if (v.row_stride as u64) < 4 * w as u64 {
        return Err(invalid(format!(
            "{what}.row_stride = {} is less than width {w} x 4 bytes",
            v.row_stride
        )));
    }
    if v.pixels.is_null() {
        return Err(super::null(&format!("{what}.pixels")));
    }
    let row = 4 * w as usize;
    let mut out = Vec::with_capacity(row * h as usize);
    for y in 0..h as usize {
        // SAFETY: the caller guarantees height * row_stride readable bytes; row <= row_stride.
        let src =
            unsafe { std::slice::from_raw_parts(v.pixels.add(y * v.row_stride as usize), row) };
        out.extend_from_slice(src);
    }
    Ok(out)
}

/// Replaces the result's face layers with an external model's (`*desc`: brow + lash, base skin with eye
/// white, iris; each exactly the `stdgen_result_face_input` size), validated, and recomputes from them the
/// eye-opening masks (each iris' opaque region picks the base skin's eye white under it; the brow/lash
/// layer's opaque regions touching that eye white are its lash line; the opening is both with holes
/// filled), each iris' ellipse and centre, the gaze contract (travel, range maps), the iris and brow/lash
/// primitives and textures and the eye-mask texture, and merges the new base skin into the body's base
/// colour texture (over the face region). The texture list may grow (a result whose eyes were not found
/// gains the face's textures). On any failure nothing changes.
///
/// Statuses: OK, NULL_POINTER (desc, a layer or its pixels), STRUCT_SIZE, INVALID_ARGUMENT (no face chart;
/// a layer of the wrong size or format, a row stride under `4 * width`; a base skin not opaque over the
/// face region; an iris layer without one opaque region per eye; no eye white under an iris: the message
/// names the layer, the value and where), INTERNAL.
/// Thread-safe, also while other threads read the result: views handed out before the call (layers,
/// textures, the gaze reason, face input) stay valid and unchanged until the result is destroyed (the
/// superseded face is kept); views taken after it show the new face. Two calls at once apply one after
/// the other.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_set_face_layers(
    result: *const stdgen_result,
    desc: *const stdgen_face_layers_desc,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header desc is NULL or a valid descriptor.
        let d = unsafe { super::read_desc(desc, "desc") }?;
        let _writer = r.face_writer.lock();
        let state = r.face_state();
        let f = face_of(r, &state)?;
        let (w, h) = (f.crop[2], f.crop[3]);
        // SAFETY: per the header each layer is NULL or a valid image.
        let brow_lash = unsafe { layer_image(d.brow_lash, "desc.brow_lash", w, h) }?;
        // SAFETY: as above.
        let base_skin = unsafe { layer_image(d.base_skin, "desc.base_skin", w, h) }?;
        // SAFETY: as above.
        let iris = unsafe { layer_image(d.iris, "desc.iris", w, h) }?;
        let body = r.layer(r.body_index())?;
        let (chart, tex) = match (&body.face_chart, &body.textures) {
            (Some(c), Some(t)) => (c, t),
            _ => {
                return Err(Failure(
                    super::STDGEN_STATUS_INTERNAL,
                    "a face without the body's face chart or textures".into(),
                ))
            }
        };
        let layers = crate::face::ExternalLayers {
            brow_lash: &brow_lash,
            base_skin: &base_skin,
            iris: &iris,
        };
        let new_face = f.with_layers(&body.mesh, chart, &layers)?;
        let mut base_color = state
            .replaced
            .as_ref()
            .map_or(&tex.base_color, |(_, b)| b)
            .clone();
        crate::pipeline::face::merge_base_skin(&new_face, &mut base_color);
        r.push_face_state(FaceState::new(&r.character, Some((new_face, base_color))));
        Ok(())
    })
}
