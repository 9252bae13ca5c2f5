//! The result handle: a generated character and borrowed views of its layers.

use super::{boundary, null, stdgen_status, Failure, STDGEN_STATUS_INVALID_ARGUMENT};
use crate::pipeline::Character;
use crate::Error;
use std::ffi::{c_char, CStr, CString};
use std::path::Path;

/// A generated layered character. Opaque; used by one thread at a time.
pub struct stdgen_result {
    pub(crate) character: Character,
    names: Vec<CString>,
}

impl stdgen_result {
    pub(crate) fn new(character: Character) -> Self {
        let names = character
            .layers
            .iter()
            .map(|l| CString::new(l.layer.name()).unwrap_or_default())
            .collect();
        stdgen_result { character, names }
    }
}

/// A borrowed view of one layer, valid until its result is destroyed. Arrays are tightly packed:
/// `positions` and `normals` hold 3 floats per vertex, `colors` 4 (RGBA in [0,1]), `indices` 3 per
/// triangle (counter-clockwise front faces). Frame: glTF's (+Y up, the character faces +Z, metres).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_layer_view {
    /// Set by the caller to `sizeof(stdgen_layer_view)` before the call.
    pub struct_size: u32,
    /// `STDGEN_LAYER_*` bit of this layer.
    pub semantic: u32,
    /// NUL-terminated layer name ("body", "cloth", "hair", "whole", "nohair").
    pub name: *const c_char,
    /// Vertex count.
    pub vertex_count: u32,
    /// Index count (3 per triangle).
    pub index_count: u32,
    /// `vertex_count * 3` floats.
    pub positions: *const f32,
    /// `vertex_count * 3` floats, unit length (zero for a vertex no triangle uses).
    pub normals: *const f32,
    /// `vertex_count * 4` floats.
    pub colors: *const f32,
    /// `index_count` indices.
    pub indices: *const u32,
    /// Bounds minimum (x, y, z).
    pub bounds_min: [f32; 3],
    /// Bounds maximum (x, y, z).
    pub bounds_max: [f32; 3],
    /// 1 when the field had nothing of this layer (the mesh is then empty).
    pub empty: u32,
}

/// Number of layers in `result` (written to `*count`).
///
/// Use a result from one thread at a time.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer_count(
    result: *const stdgen_result,
    count: *mut u32,
) -> stdgen_status {
    boundary(|| {
        if result.is_null() {
            return Err(null("result"));
        }
        if count.is_null() {
            return Err(null("count"));
        }
        // SAFETY: live result per the header; count is writable.
        unsafe { *count = (*result).character.layers.len() as u32 };
        Ok(())
    })
}

/// Fills `*view` (whose `struct_size` the caller set) with borrowed pointers into layer `index` of
/// `result`; the pointers stay valid until `stdgen_result_destroy(result)`.
///
/// Use a result from one thread at a time.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer(
    result: *const stdgen_result,
    index: u32,
    view: *mut stdgen_layer_view,
) -> stdgen_status {
    boundary(|| {
        if result.is_null() {
            return Err(null("result"));
        }
        // SAFETY: per the header the caller set struct_size in *view.
        let size = if view.is_null() {
            return Err(null("view"));
        } else {
            // SAFETY: non-NULL, and per the header the caller set struct_size in *view.
            unsafe { (*view).struct_size }
        } as usize;
        if size < std::mem::size_of::<stdgen_layer_view>() {
            return Err(Failure(
                super::STDGEN_STATUS_STRUCT_SIZE,
                format!(
                    "view.struct_size = {size} is smaller than {}",
                    std::mem::size_of::<stdgen_layer_view>()
                ),
            ));
        }
        // SAFETY: live result.
        let r = unsafe { &*result };
        let n = r.character.layers.len();
        let l = r.character.layers.get(index as usize).ok_or_else(|| {
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!("layer index {index} out of range (the result has {n} layers)"),
            )
        })?;
        let m = &l.mesh;
        let v = stdgen_layer_view {
            struct_size: std::mem::size_of::<stdgen_layer_view>() as u32,
            semantic: 1 << l.layer.level(),
            name: r.names[index as usize].as_ptr(),
            vertex_count: m.positions.len() as u32,
            index_count: m.indices.len() as u32,
            positions: m.positions.as_ptr() as *const f32,
            normals: m.normals.as_ptr() as *const f32,
            colors: m.colors.as_ptr() as *const f32,
            indices: m.indices.as_ptr(),
            bounds_min: l.bounds.0,
            bounds_max: l.bounds.1,
            empty: l.empty as u32,
        };
        // SAFETY: view is non-null and large enough (checked above).
        unsafe { view.write(v) };
        Ok(())
    })
}

/// Writes `result` as GLB (one named node/mesh per non-empty layer) to the UTF-8 `path`. Nothing is
/// written on failure (the file is created atomically).
///
/// Use a result from one thread at a time.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_save_glb(
    result: *const stdgen_result,
    path: *const c_char,
) -> stdgen_status {
    boundary(|| {
        if result.is_null() {
            return Err(null("result"));
        }
        if path.is_null() {
            return Err(null("path"));
        }
        // SAFETY: NUL-terminated string per the header.
        let p = unsafe { CStr::from_ptr(path) }
            .to_str()
            .map_err(|_| Error::invalid("path is not valid UTF-8"))?;
        if p.is_empty() {
            return Err(Error::invalid("path is empty").into());
        }
        // SAFETY: live result.
        crate::export::save_glb(&unsafe { &*result }.character, Path::new(p))?;
        Ok(())
    })
}

/// Destroys a result; NULL does nothing. Views into it become invalid.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_destroy(result: *mut stdgen_result) {
    if result.is_null() {
        return;
    }
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: result came from a stdgen_generate_* call and is destroyed once.
        drop(unsafe { Box::from_raw(result) });
    }));
}
