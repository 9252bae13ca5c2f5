//! Helpers of the C ABI tests: the last error message, a validating context, and the face tests' small
//! generated character.

use std::ffi::CStr;
use stdgen::ffi::*;

/// The calling thread's last error message.
pub fn message() -> String {
    // SAFETY: a NUL-terminated string valid until the next failing call on this thread.
    unsafe { CStr::from_ptr(stdgen_last_error_message()) }
        .to_string_lossy()
        .into_owned()
}

/// A context on the default device with the validation layer on.
pub fn context() -> *mut stdgen_context {
    let cd = stdgen_context_desc {
        struct_size: std::mem::size_of::<stdgen_context_desc>() as u32,
        abi_version: STDGEN_ABI_VERSION,
        device_index: -1,
        flags: STDGEN_CONTEXT_VALIDATION,
    };
    let mut ctx = std::ptr::null_mut();
    // SAFETY: valid descriptor and out pointer.
    let st = unsafe { stdgen_context_create(&cd, &mut ctx) };
    assert_eq!(st, 0, "{}", message());
    ctx
}

/// The reference character's body at 64x64x96, 8000 triangles, `texture_size` textures (0: none): the
/// smallest character whose face the decomposition finds.
pub fn generate_face_character(ctx: *mut stdgen_context, texture_size: u32) -> *mut stdgen_result {
    // SAFETY: all-zero is a valid generate descriptor (defaults).
    let zero: stdgen_generate_desc = unsafe { std::mem::zeroed() };
    let d = stdgen_generate_desc {
        struct_size: std::mem::size_of::<stdgen_generate_desc>() as u32,
        grid_x: 64,
        grid_y: 64,
        grid_z: 96,
        layers: STDGEN_LAYER_BODY,
        texture_size,
        triangles: [8000; 5],
        ..zero
    };
    let mut out = std::ptr::null_mut();
    // SAFETY: live context, valid descriptor and out pointer.
    let st = unsafe { stdgen_generate_reference(ctx, &d, &mut out) };
    assert_eq!(st, 0, "{}", message());
    out
}

/// `stdgen_result_gaze` of `r`, asserting success.
pub fn gaze(r: *const stdgen_result) -> stdgen_gaze_view {
    // SAFETY: all-zero is valid for the view; the library fills it.
    let mut g: stdgen_gaze_view = unsafe { std::mem::zeroed() };
    g.struct_size = std::mem::size_of::<stdgen_gaze_view>() as u32;
    // SAFETY: live result, writable view.
    assert_eq!(unsafe { stdgen_result_gaze(r, &mut g) }, 0, "{}", message());
    g
}
