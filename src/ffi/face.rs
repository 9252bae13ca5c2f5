//! The face of a result through the C ABI: the gaze contract (`stdgen_result_gaze`, `stdgen_result_eye`,
//! `stdgen_gaze_offset`) and the iris and brow/lash overlay primitives (`stdgen_result_face_primitive`).
//! Their textures are in the result's texture list (`STDGEN_TEXTURE_IRIS`, `STDGEN_TEXTURE_BROW_LASH`).

use super::{
    abi_struct, boundary, handle, out_size, stdgen_layer_view, stdgen_result, stdgen_status,
    write_out, Failure, STDGEN_EYE_VIEW_SIZE_V2, STDGEN_GAZE_VIEW_SIZE_V2, STDGEN_LAYER_BODY,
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

/// The eyes of `r`, or why there are none.
fn eyes(r: &stdgen_result) -> Result<&[EyeGaze], String> {
    match &r.character.face {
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
        let (available, count) = match eyes(r) {
            Ok(e) => (1, e.len() as u32),
            Err(_) => (0, 0),
        };
        let v = stdgen_gaze_view {
            struct_size: 0,
            available,
            reason: r.face_reason.as_ptr(),
            eye_count: count,
            suggested_yaw_deg: crate::face::gaze::SUGGESTED_YAW_DEG,
            suggested_pitch_deg: crate::face::gaze::SUGGESTED_PITCH_DEG,
            iris_texture: r.texture_index(body, super::STDGEN_TEXTURE_IRIS),
            brow_lash_texture: r.texture_index(body, super::STDGEN_TEXTURE_BROW_LASH),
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
        let eyes = eyes(r).map_err(|m| {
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
        let size = r
            .character
            .face
            .as_ref()
            .map_or(1.0, |f| f.texture_size.max(1) as f32);
        let centre = r
            .character
            .face
            .as_ref()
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
        let eyes = eyes(r).map_err(|m| {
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
        let prim = r.face_primitive(which).ok_or_else(|| {
            let why = eyes(r).err().unwrap_or_else(|| "no such primitive".into());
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
            base_color_texture: r.texture_index(r.body_index(), kind),
            normal_texture: super::STDGEN_NO_TEXTURE,
            reserved: 0,
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}
