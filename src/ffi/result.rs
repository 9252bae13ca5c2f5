//! The result handle: a generated character and borrowed views of its layers.

use super::{
    abi_struct, boundary, handle, null, out_size, release, stdgen_status, write_out, Failure,
    STDGEN_LAYER_VIEW_SIZE_V2, STDGEN_STATUS_INVALID_ARGUMENT,
};
use crate::pipeline::Character;
use crate::Error;
use std::ffi::{c_char, CStr, CString};
use std::path::Path;
use std::sync::Arc;

/// A generated layered character. Opaque and immutable: any number of threads may read one result at once.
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

    /// A new handle owning `character` (also for tests that make a character by hand; release it with
    /// `stdgen_result_destroy`).
    #[doc(hidden)]
    pub fn new_handle(character: Character) -> *mut stdgen_result {
        Arc::into_raw(Arc::new(stdgen_result::new(character))) as *mut stdgen_result
    }

    /// Layer `index`, or an error naming it and the layer count.
    pub(crate) fn layer(&self, index: u32) -> Result<&crate::pipeline::CharacterLayer, Failure> {
        let n = self.character.layers.len();
        self.character.layers.get(index as usize).ok_or_else(|| {
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!("layer index {index} out of range (the result has {n} layers)"),
            )
        })
    }
}

/// A borrowed view of one layer, valid until its result is destroyed. Arrays are tightly packed:
/// `positions` and `normals` hold 3 floats per vertex, `colors` 4 (RGBA in [0,1]), `indices` 3 per
/// triangle (counter-clockwise front faces). Frame: glTF's (+Y up, the character faces +Z, metres).
/// `stdgen_result_layer_copy` writes the same data in the caller's formats, strides, frame and winding.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_layer_view {
    /// Set by the caller to `sizeof(stdgen_layer_view)` (at least `STDGEN_LAYER_VIEW_SIZE_V2`) before the
    /// call; stdgen sets it to the number of bytes it filled.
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
    /// 1 when `uvs` holds texture coordinates, else 0.
    pub has_uvs: u32,
    /// `vertex_count * 2` floats (glTF convention: (0, 0) is the image's top-left), or NULL (`has_uvs` = 0).
    pub uvs: *const f32,
}
abi_struct!(stdgen_layer_view, STDGEN_LAYER_VIEW_SIZE_V2, uvs: *const f32);

/// Number of layers in `result` (written to `*count`).
///
/// Statuses: OK, NULL_POINTER, INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer_count(
    result: *const stdgen_result,
    count: *mut u32,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        if count.is_null() {
            return Err(null("count"));
        }
        // SAFETY: count is writable.
        unsafe { *count = r.character.layers.len() as u32 };
        Ok(())
    })
}

/// Fills `*view` (whose `struct_size` the caller set) with borrowed pointers into layer `index` of
/// `result`; the pointers stay valid until `stdgen_result_destroy(result)`. Nothing is written on failure.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (index out of range), INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer(
    result: *const stdgen_result,
    index: u32,
    view: *mut stdgen_layer_view,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *view.
        let n = unsafe { out_size(view, "view") }?;
        let l = r.layer(index)?;
        let m = &l.mesh;
        let has_uvs = !m.uvs.is_empty() && m.uvs.len() == m.positions.len();
        let v = stdgen_layer_view {
            struct_size: 0,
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
            has_uvs: has_uvs as u32,
            uvs: if has_uvs {
                m.uvs.as_ptr() as *const f32
            } else {
                std::ptr::null()
            },
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}

/// Writes `result` as GLB (one named node/mesh per non-empty layer) to the UTF-8 `path`. Nothing is
/// written on failure (the file is created atomically).
///
/// Statuses: OK, NULL_POINTER, INVALID_ARGUMENT, IO, INTERNAL. Thread-safe (two saves to one path race:
/// the last rename wins, each file is whole).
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
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        crate::export::save_glb(&r.character, Path::new(p))?;
        Ok(())
    })
}

/// Releases a result; NULL does nothing. Views into it become invalid.
///
/// Returns no status. The handle is invalid afterwards: no other thread may be using it.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_destroy(result: *mut stdgen_result) {
    let _ = boundary(|| {
        // SAFETY: result is NULL or came from stdgen; destroyed once.
        unsafe { release(result as *const stdgen_result) };
        Ok(())
    });
}

const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<stdgen_result>();
};
