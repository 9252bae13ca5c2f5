//! Levels of detail of a result's layers through the C ABI: `stdgen_result_lod_count` and
//! `stdgen_result_layer_lod` (borrowed index buffers over the layer's own vertices);
//! `stdgen_copy_desc.lod` copies a level's indices in the caller's format and winding.

use super::{
    abi_struct, boundary, handle, null, out_size, stdgen_result, stdgen_status, write_out, Failure,
    STDGEN_LOD_VIEW_SIZE_V2, STDGEN_STATUS_INVALID_ARGUMENT,
};
use crate::pipeline::CharacterLayer;

/// One level of detail of a layer (`stdgen_result_layer_lod`). Level 0 is the layer itself (the
/// indices of `stdgen_layer_view`); levels 1.. are coarser index buffers over the same vertices, so the
/// layer's positions, normals, UVs, tangents and textures serve every level.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_lod_view {
    /// Set by the caller to `sizeof(stdgen_lod_view)` (at least `STDGEN_LOD_VIEW_SIZE_V2`) before the
    /// call; stdgen sets it to the number of bytes it filled.
    pub struct_size: u32,
    /// The level (0 = the layer's own triangles).
    pub lod: u32,
    /// Indices (3 per triangle, counter-clockwise front faces, into the layer's vertices).
    pub index_count: u32,
    /// Triangles (`index_count / 3`).
    pub triangle_count: u32,
    /// The indices; valid until the result is destroyed.
    pub indices: *const u32,
    /// meshoptimizer's error estimate of this level against level 0, metres (0 for level 0).
    pub error: f32,
    /// Below this screen coverage (the layer's largest extent as a fraction of a 1080-pixel viewport's
    /// height) the level's error is under one pixel; 1 for level 0. Decreasing from level to level (the
    /// GLB's `MSFT_screencoverage`).
    pub screen_coverage: f32,
    /// The fraction of level 0's triangles asked for (1 for level 0).
    pub ratio: f32,
    /// Reserved, 0.
    pub reserved: u32,
}
abi_struct!(stdgen_lod_view, STDGEN_LOD_VIEW_SIZE_V2, reserved: u32);

/// The indices of level `lod` of layer `l` (index `layer`), or an error naming the level and the count.
pub(crate) fn level_indices(l: &CharacterLayer, layer: u32, lod: u32) -> Result<&[u32], Failure> {
    match lod {
        0 => Ok(&l.mesh.indices),
        k => l
            .lods
            .get(k as usize - 1)
            .map(|d| d.indices.as_slice())
            .ok_or_else(|| out_of_range(l, layer, lod)),
    }
}

fn out_of_range(l: &CharacterLayer, layer: u32, lod: u32) -> Failure {
    Failure(
        STDGEN_STATUS_INVALID_ARGUMENT,
        format!(
            "lod {lod} out of range (layer {layer} '{}' has {} levels: 0 ..= {})",
            l.layer.name(),
            l.lods.len() + 1,
            l.lods.len()
        ),
    )
}

/// Number of levels of detail of layer `layer` (written to `*count`): 1 (the layer itself) plus the
/// extra levels asked for with `stdgen_generate_desc.lod_count`.
///
/// Statuses: OK, NULL_POINTER, INVALID_ARGUMENT (layer index out of range), INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_lod_count(
    result: *const stdgen_result,
    layer: u32,
    count: *mut u32,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        if count.is_null() {
            return Err(null("count"));
        }
        let l = r.layer(layer)?;
        // SAFETY: count is writable.
        unsafe { *count = l.lods.len() as u32 + 1 };
        Ok(())
    })
}

/// Fills `*view` (whose `struct_size` the caller set) with level `lod` of layer `layer` of `result`; the
/// pointer stays valid until `stdgen_result_destroy(result)`. Nothing is written on failure.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (layer index or level out of range),
/// INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer_lod(
    result: *const stdgen_result,
    layer: u32,
    lod: u32,
    view: *mut stdgen_lod_view,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *view.
        let n = unsafe { out_size(view, "view") }?;
        let l = r.layer(layer)?;
        let indices = level_indices(l, layer, lod)?;
        let (error, screen_coverage, ratio) = match lod {
            0 => (0.0, 1.0, 1.0),
            k => {
                let d = &l.lods[k as usize - 1];
                (d.error, d.screen_coverage, d.ratio)
            }
        };
        let v = stdgen_lod_view {
            struct_size: 0,
            lod,
            index_count: indices.len() as u32,
            triangle_count: (indices.len() / 3) as u32,
            indices: indices.as_ptr(),
            error,
            screen_coverage,
            ratio,
            reserved: 0,
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}
