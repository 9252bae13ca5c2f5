//! Copy-out: a layer written into the caller's own (e.g. mapped GPU) buffers, in the caller's formats,
//! strides, frame and winding.

use super::lod::level_indices;
use super::result::layer_tangents;
use super::{
    abi_struct, boundary, handle, out_size, read_desc, stdgen_result, stdgen_status, write_out,
    Failure, STDGEN_COPY_DESC_SIZE_V2, STDGEN_COPY_SIZES_SIZE_V2, STDGEN_STATUS_BUFFER_TOO_SMALL,
    STDGEN_STATUS_FORMAT_UNSUPPORTED, STDGEN_STATUS_INVALID_ARGUMENT,
};
use crate::mesh::Mesh;
use std::ffi::c_void;

/// `stdgen_copy_desc.frame`: glTF's frame as the layer views give it: +Y up, the character faces +Z, +X is
/// its left, metres, right-handed. Godot 4 uses the same frame (Y up, metres, models face +Z =
/// `Vector3.MODEL_FRONT`); see `STDGEN_WINDING_CW` for its winding.
pub const STDGEN_FRAME_GLTF: u32 = 0;
/// Godot: the same as `STDGEN_FRAME_GLTF`.
pub const STDGEN_FRAME_GODOT: u32 = 0;
/// Unreal: +Z up, the character faces +X, +Y is its right, centimetres, left-handed. A glTF point
/// (x, y, z) becomes (100 z, -100 x, 100 y); a normal (x, y, z) becomes (z, -x, y). The mapping mirrors
/// (determinant -1), as going from a right- to a left-handed frame must: the character looks the same.
pub const STDGEN_FRAME_UNREAL: u32 = 1;

/// `stdgen_copy_desc.winding`: keep the layer's order (counter-clockwise front faces in glTF's frame).
pub const STDGEN_WINDING_CCW: u32 = 0;
/// Reverse every triangle (a, b, c) -> (a, c, b). Godot's `ArrayMesh` wants this (its front faces are
/// clockwise, in glTF's frame: `STDGEN_FRAME_GODOT` + `STDGEN_WINDING_CW`), and so does Unreal's
/// ProceduralMeshComponent with `STDGEN_FRAME_UNREAL` (front faces clockwise as seen in its left-handed
/// frame). The winding is never changed by the frame: ask for the one your engine wants.
pub const STDGEN_WINDING_CW: u32 = 1;

/// `stdgen_copy_desc.index_format`: 32-bit indices.
pub const STDGEN_INDEX_U32: u32 = 0;
/// 16-bit indices; refused (`STDGEN_STATUS_FORMAT_UNSUPPORTED`) for a layer of more than 65536 vertices.
pub const STDGEN_INDEX_U16: u32 = 1;
/// 16-bit indices where they fit, else 32-bit (`stdgen_copy_sizes.index_size` says which).
pub const STDGEN_INDEX_AUTO: u32 = 2;

/// `stdgen_copy_desc.color_format`: 4 floats (RGBA in [0, 1]) per vertex.
pub const STDGEN_COLOR_F32X4: u32 = 0;
/// 4 bytes (RGBA, round(255 c)) per vertex.
pub const STDGEN_COLOR_UNORM8X4: u32 = 1;

/// `stdgen_copy_desc.uv_format`: 2 floats per vertex.
pub const STDGEN_UV_F32X2: u32 = 0;
/// 2 IEEE half floats per vertex.
pub const STDGEN_UV_F16X2: u32 = 1;

/// One caller buffer of `stdgen_copy_desc`. `data = NULL`: this attribute is not copied.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_buffer {
    /// Where element 0 goes.
    pub data: *mut c_void,
    /// Bytes writable from `data`: at least `(count - 1) * stride + element size` (see
    /// `stdgen_result_layer_copy_bounds`), else `STDGEN_STATUS_BUFFER_TOO_SMALL` and nothing is written.
    pub size: u64,
    /// Bytes from one element's start to the next; 0 = the element size (tightly packed). Bytes between
    /// elements are left untouched.
    pub stride: u32,
    /// Zero.
    pub reserved: u32,
}

/// How `stdgen_result_layer_copy` writes a layer. Zero-initialise, set `struct_size`; zeros mean glTF
/// frame, counter-clockwise, 32-bit indices, f32 colours and UVs, nothing copied.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_copy_desc {
    /// `sizeof(stdgen_copy_desc)`; at least `STDGEN_COPY_DESC_SIZE_V2`.
    pub struct_size: u32,
    /// `STDGEN_FRAME_*`: applies to positions and normals.
    pub frame: u32,
    /// `STDGEN_WINDING_*`.
    pub winding: u32,
    /// `STDGEN_INDEX_*`.
    pub index_format: u32,
    /// `STDGEN_COLOR_*`.
    pub color_format: u32,
    /// `STDGEN_UV_*`.
    pub uv_format: u32,
    /// 3 floats per vertex.
    pub positions: stdgen_buffer,
    /// 3 floats per vertex (unit length, or zero for a vertex no triangle uses).
    pub normals: stdgen_buffer,
    /// Per `color_format`.
    pub colors: stdgen_buffer,
    /// Per `uv_format`; only for a layer with texture coordinates (`stdgen_copy_sizes.has_uvs`), else
    /// `STDGEN_STATUS_FORMAT_UNSUPPORTED`.
    pub uvs: stdgen_buffer,
    /// 4 floats per vertex (xyz, handedness w), only for a layer with baked textures
    /// (`stdgen_copy_sizes.has_tangents`), else `STDGEN_STATUS_FORMAT_UNSUPPORTED`. In `STDGEN_FRAME_UNREAL`
    /// xyz maps as normals do and w is negated: that mapping mirrors (determinant -1), and for a mirror M
    /// cross(M n, M t) = -M cross(n, t), so keeping bitangent = cross(normal, tangent) * w pointing where
    /// the texture's +V does needs -w.
    pub tangents: stdgen_buffer,
    /// 3 indices per triangle, per `index_format`.
    pub indices: stdgen_buffer,
    // ---- Appended after the first ABI 2 layout (a caller with STDGEN_COPY_DESC_SIZE_V2 bytes gets level 0) ----
    /// The level of detail whose indices `indices` receives (0 = the layer's own, ..
    /// `stdgen_result_lod_count` - 1); the vertex attributes are the same for every level. Out of range:
    /// `STDGEN_STATUS_INVALID_ARGUMENT`.
    pub lod: u32,
    /// Reserved, 0.
    pub reserved: u32,
}
abi_struct!(stdgen_copy_desc, STDGEN_COPY_DESC_SIZE_V2, reserved: u32);

/// What a copy of a layer needs, from `stdgen_result_layer_copy_bounds`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_copy_sizes {
    /// Set by the caller (at least `STDGEN_COPY_SIZES_SIZE_V2`); stdgen sets it to the bytes it filled.
    pub struct_size: u32,
    /// Vertices.
    pub vertex_count: u32,
    /// Indices (3 per triangle).
    pub index_count: u32,
    /// Bytes per index the descriptor's `index_format` gives for this layer (2 or 4).
    pub index_size: u32,
    /// 1 when the layer has texture coordinates.
    pub has_uvs: u32,
    /// 1 when the layer has tangents (layers with baked textures).
    pub has_tangents: u32,
    /// Bytes the positions buffer needs at the descriptor's stride.
    pub positions_bytes: u64,
    /// Bytes the normals buffer needs.
    pub normals_bytes: u64,
    /// Bytes the colours buffer needs.
    pub colors_bytes: u64,
    /// Bytes the UV buffer needs (0 without UVs).
    pub uvs_bytes: u64,
    /// Bytes the tangents buffer needs (0 without tangents).
    pub tangents_bytes: u64,
    /// Bytes the index buffer needs.
    pub indices_bytes: u64,
}
abi_struct!(stdgen_copy_sizes, STDGEN_COPY_SIZES_SIZE_V2, indices_bytes: u64);

fn invalid(msg: String) -> Failure {
    Failure(STDGEN_STATUS_INVALID_ARGUMENT, msg)
}

/// One attribute's layout: element size, stride and bytes needed for `count` elements.
#[derive(Clone, Copy)]
struct Slot {
    elem: usize,
    stride: usize,
    count: usize,
}

impl Slot {
    fn new(name: &str, b: &stdgen_buffer, elem: usize, count: usize) -> Result<Slot, Failure> {
        let stride = if b.stride == 0 {
            elem
        } else {
            b.stride as usize
        };
        if stride < elem {
            return Err(invalid(format!(
                "copy.{name}.stride = {} is less than the element size, {elem} bytes",
                b.stride
            )));
        }
        Ok(Slot {
            elem,
            stride,
            count,
        })
    }

    fn needed(&self) -> u64 {
        if self.count == 0 {
            0
        } else {
            ((self.count - 1) * self.stride + self.elem) as u64
        }
    }
}

/// The checked plan of a copy.
struct Plan {
    index_size: usize,
    has_uvs: bool,
    has_tangents: bool,
    positions: Slot,
    normals: Slot,
    colors: Slot,
    uvs: Slot,
    tangents: Slot,
    indices: Slot,
}

fn plan(
    name: &str,
    m: &Mesh,
    indices: &[u32],
    tangents: Option<&[[f32; 4]]>,
    d: &stdgen_copy_desc,
) -> Result<Plan, Failure> {
    if d.frame > STDGEN_FRAME_UNREAL {
        return Err(invalid(format!(
            "copy.frame = {} is not STDGEN_FRAME_GLTF (0) or STDGEN_FRAME_UNREAL (1)",
            d.frame
        )));
    }
    if d.winding > STDGEN_WINDING_CW {
        return Err(invalid(format!(
            "copy.winding = {} is not STDGEN_WINDING_CCW (0) or STDGEN_WINDING_CW (1)",
            d.winding
        )));
    }
    let nv = m.positions.len();
    let fits16 = nv <= 1 << 16;
    let index_size = match d.index_format {
        STDGEN_INDEX_U32 => 4,
        STDGEN_INDEX_U16 if fits16 => 2,
        STDGEN_INDEX_U16 => {
            return Err(Failure(
                STDGEN_STATUS_FORMAT_UNSUPPORTED,
                format!(
                    "copy.index_format = STDGEN_INDEX_U16, but layer '{name}' has {nv} vertices: its indices do not fit in 16 bits (use STDGEN_INDEX_U32 or STDGEN_INDEX_AUTO)"
                ),
            ))
        }
        STDGEN_INDEX_AUTO => {
            if fits16 {
                2
            } else {
                4
            }
        }
        f => {
            return Err(invalid(format!(
            "copy.index_format = {f} is not STDGEN_INDEX_U32 (0), STDGEN_INDEX_U16 (1) or STDGEN_INDEX_AUTO (2)"
        )))
        }
    };
    let color = match d.color_format {
        STDGEN_COLOR_F32X4 => 16,
        STDGEN_COLOR_UNORM8X4 => 4,
        f => {
            return Err(invalid(format!(
            "copy.color_format = {f} is not STDGEN_COLOR_F32X4 (0) or STDGEN_COLOR_UNORM8X4 (1)"
        )))
        }
    };
    let uv = match d.uv_format {
        STDGEN_UV_F32X2 => 8,
        STDGEN_UV_F16X2 => 4,
        f => {
            return Err(invalid(format!(
                "copy.uv_format = {f} is not STDGEN_UV_F32X2 (0) or STDGEN_UV_F16X2 (1)"
            )))
        }
    };
    let has_uvs = !m.uvs.is_empty() && m.uvs.len() == nv;
    let has_tangents = tangents.is_some();
    Ok(Plan {
        index_size,
        has_uvs,
        has_tangents,
        positions: Slot::new("positions", &d.positions, 12, nv)?,
        normals: Slot::new("normals", &d.normals, 12, nv)?,
        colors: Slot::new("colors", &d.colors, color, nv)?,
        uvs: Slot::new("uvs", &d.uvs, uv, if has_uvs { nv } else { 0 })?,
        tangents: Slot::new(
            "tangents",
            &d.tangents,
            16,
            if has_tangents { nv } else { 0 },
        )?,
        indices: Slot::new("indices", &d.indices, index_size, indices.len())?,
    })
}

fn frame_vec(frame: u32, v: [f32; 3], scale: f32) -> [f32; 3] {
    match frame {
        STDGEN_FRAME_UNREAL => [scale * v[2], -scale * v[0], scale * v[1]],
        _ => v,
    }
}

/// Writes `count` elements of `elem` bytes, each made by `f(i, &mut bytes)`, at `b.data` with `stride`.
///
/// # Safety
/// `b.data` is non-NULL with at least `slot.needed()` writable bytes.
unsafe fn fill(b: &stdgen_buffer, slot: Slot, mut f: impl FnMut(usize, &mut [u8])) {
    let mut tmp = [0u8; 16];
    for i in 0..slot.count {
        f(i, &mut tmp[..slot.elem]);
        // SAFETY: i * stride + elem <= needed() <= the buffer's size, per the caller.
        unsafe {
            std::ptr::copy_nonoverlapping(
                tmp.as_ptr(),
                (b.data as *mut u8).add(i * slot.stride),
                slot.elem,
            )
        };
    }
}

fn put_f32s(out: &mut [u8], v: &[f32]) {
    for (o, x) in out.chunks_exact_mut(4).zip(v) {
        o.copy_from_slice(&x.to_ne_bytes());
    }
}

/// Fills `*sizes` with the counts and the byte sizes each buffer of `desc` needs for layer `layer` (the
/// buffers' `data` and `size` are ignored). Nothing is written on failure.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (layer index, `lod`, an unknown format, a
/// stride below the element size), FORMAT_UNSUPPORTED (16-bit indices that do not fit), INTERNAL.
/// Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer_copy_bounds(
    result: *const stdgen_result,
    layer: u32,
    desc: *const stdgen_copy_desc,
    sizes: *mut stdgen_copy_sizes,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "copy") }?;
        // SAFETY: per the header.
        let n = unsafe { out_size(sizes, "sizes") }?;
        let l = r.layer(layer)?;
        let indices = level_indices(l, layer, d.lod)?;
        let p = plan(l.layer.name(), &l.mesh, indices, layer_tangents(l), &d)?;
        let s = stdgen_copy_sizes {
            struct_size: 0,
            vertex_count: l.mesh.positions.len() as u32,
            index_count: indices.len() as u32,
            index_size: p.index_size as u32,
            has_uvs: p.has_uvs as u32,
            has_tangents: p.has_tangents as u32,
            positions_bytes: p.positions.needed(),
            normals_bytes: p.normals.needed(),
            colors_bytes: p.colors.needed(),
            uvs_bytes: p.uvs.needed(),
            tangents_bytes: p.tangents.needed(),
            indices_bytes: p.indices.needed(),
        };
        // SAFETY: sizes holds n bytes.
        unsafe { write_out(sizes, s, n) };
        Ok(())
    })
}

/// Writes layer `layer` of `result` into the caller's buffers named in `desc` (those with `data != NULL`),
/// in its formats, strides, frame and winding. Every buffer is checked before anything is written: on
/// failure nothing is.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (layer index, `lod`, an unknown format, a
/// stride below the element size), BUFFER_TOO_SMALL (the message names the buffer, its size and the size needed),
/// FORMAT_UNSUPPORTED (16-bit indices that do not fit; UVs or tangents the layer does not have), INTERNAL.
/// Thread-safe (several threads may copy from one result at once; their buffers must not overlap).
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer_copy(
    result: *const stdgen_result,
    layer: u32,
    desc: *const stdgen_copy_desc,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header.
        let d = unsafe { read_desc(desc, "copy") }?;
        let l = r.layer(layer)?;
        let name = l.layer.name();
        let m = &l.mesh;
        let tangents = layer_tangents(l);
        let indices = level_indices(l, layer, d.lod)?;
        let p = plan(name, m, indices, tangents, &d)?;
        let buffers = [
            ("positions", &d.positions, p.positions),
            ("normals", &d.normals, p.normals),
            ("colors", &d.colors, p.colors),
            ("uvs", &d.uvs, p.uvs),
            ("tangents", &d.tangents, p.tangents),
            ("indices", &d.indices, p.indices),
        ];
        for (what, b, slot) in buffers {
            if b.data.is_null() {
                continue;
            }
            if what == "uvs" && !p.has_uvs {
                return Err(Failure(
                    STDGEN_STATUS_FORMAT_UNSUPPORTED,
                    format!("copy.uvs: layer '{name}' has no texture coordinates"),
                ));
            }
            if what == "tangents" && !p.has_tangents {
                return Err(Failure(
                    STDGEN_STATUS_FORMAT_UNSUPPORTED,
                    format!("copy.tangents: layer '{name}' has no tangents"),
                ));
            }
            if b.size < slot.needed() {
                return Err(Failure(
                    STDGEN_STATUS_BUFFER_TOO_SMALL,
                    format!(
                        "copy.{what}.size = {} bytes is less than the {} needed ({} elements of {} bytes, stride {})",
                        b.size,
                        slot.needed(),
                        slot.count,
                        slot.elem,
                        slot.stride
                    ),
                ));
            }
        }
        let (frame, scale) = match d.frame {
            STDGEN_FRAME_UNREAL => (STDGEN_FRAME_UNREAL, 100.0),
            f => (f, 1.0),
        };
        // SAFETY (all fills below): data is non-NULL and holds needed() bytes (checked above).
        if !d.positions.data.is_null() {
            // SAFETY: see above.
            unsafe {
                fill(&d.positions, p.positions, |i, o| {
                    put_f32s(o, &frame_vec(frame, m.positions[i], scale))
                })
            };
        }
        if !d.normals.data.is_null() {
            // SAFETY: see above.
            unsafe {
                fill(&d.normals, p.normals, |i, o| {
                    put_f32s(o, &frame_vec(frame, m.normals[i], 1.0))
                })
            };
        }
        if !d.colors.data.is_null() {
            let unorm = d.color_format == STDGEN_COLOR_UNORM8X4;
            // SAFETY: see above.
            unsafe {
                fill(&d.colors, p.colors, |i, o| {
                    let c = m.colors[i];
                    if unorm {
                        for (o, x) in o.iter_mut().zip(c) {
                            *o = (x.clamp(0.0, 1.0) * 255.0).round() as u8;
                        }
                    } else {
                        put_f32s(o, &c);
                    }
                })
            };
        }
        if !d.uvs.data.is_null() {
            let half = d.uv_format == STDGEN_UV_F16X2;
            // SAFETY: see above.
            unsafe {
                fill(&d.uvs, p.uvs, |i, o| {
                    let uv = m.uvs[i];
                    if half {
                        for (o, x) in o.chunks_exact_mut(2).zip(uv) {
                            o.copy_from_slice(&half::f16::from_f32(x).to_ne_bytes());
                        }
                    } else {
                        put_f32s(o, &uv);
                    }
                })
            };
        }
        if let (false, Some(t)) = (d.tangents.data.is_null(), tangents) {
            // SAFETY: see above.
            unsafe {
                fill(&d.tangents, p.tangents, |i, o| {
                    let [x, y, z, w] = t[i];
                    let v = frame_vec(frame, [x, y, z], 1.0);
                    let w = if frame == STDGEN_FRAME_UNREAL { -w } else { w };
                    put_f32s(o, &[v[0], v[1], v[2], w]);
                })
            };
        }
        if !d.indices.data.is_null() {
            let cw = d.winding == STDGEN_WINDING_CW;
            // SAFETY: see above.
            unsafe {
                fill(&d.indices, p.indices, |i, o| {
                    // CW: (a, b, c) -> (a, c, b).
                    let k = match (cw, i % 3) {
                        (true, 1) => i + 1,
                        (true, 2) => i - 1,
                        _ => i,
                    };
                    let v = indices[k];
                    if p.index_size == 2 {
                        o.copy_from_slice(&(v as u16).to_ne_bytes());
                    } else {
                        o.copy_from_slice(&v.to_ne_bytes());
                    }
                })
            };
        }
        Ok(())
    })
}
