//! The result handle: a generated character and borrowed views of its layers.

use super::{
    abi_struct, boundary, handle, null, out_size, release, stdgen_status, write_out, Failure,
    STDGEN_LAYER_VIEW_SIZE_V2, STDGEN_STATUS_INVALID_ARGUMENT, STDGEN_TEXTURE_VIEW_SIZE_V2,
};
use crate::pipeline::Character;
use crate::Error;
use std::ffi::{c_char, CStr, CString};
use std::path::Path;
use std::sync::Arc;

/// A generated layered character. Opaque: any number of threads may read one result at once. Its meshes
/// never change; its face (layers, gaze contract, face primitives and textures, and the body's base colour
/// texture they are merged into) is replaced as a whole by `stdgen_result_set_face_layers`, and every
/// superseded face stays alive until the result is destroyed, so views handed out earlier never dangle.
pub struct stdgen_result {
    pub(crate) character: Character,
    names: Vec<CString>,
    /// The current face state, and every earlier one kept alive (see the type's docs).
    face_states: parking_lot::Mutex<FaceStates>,
    /// Held while a new face state is computed, so two replacements do not interleave.
    pub(crate) face_writer: parking_lot::Mutex<()>,
    /// Names of the face primitives ("iris", "brow_lash").
    pub(crate) face_names: [CString; 2],
    /// A generation from a picture: its A-pose image and views.
    pub(crate) pictures: Option<super::diffusion::PictureImages>,
}

/// The face part of a result that `stdgen_result_set_face_layers` replaces.
pub(crate) struct FaceState {
    /// The face and the body's base colour texture with its base skin merged, when external layers
    /// replaced the generated ones (`None`: the character's own).
    pub(crate) replaced: Option<(
        crate::pipeline::face::FaceResult,
        crate::pipeline::bake::Image,
    )>,
    /// The result's textures in `stdgen_result_texture` order: (layer index, `STDGEN_TEXTURE_*` kind).
    pub(crate) textures: Vec<(u32, u32)>,
    /// Why the result has no gaze contract (empty when it has one), for `stdgen_gaze_view.reason`.
    pub(crate) reason: CString,
}

impl FaceState {
    /// The state of `character` with `face` (and the body's base colour `base_color`) replacing its own.
    pub(crate) fn new(
        character: &Character,
        replaced: Option<(
            crate::pipeline::face::FaceResult,
            crate::pipeline::bake::Image,
        )>,
    ) -> Self {
        // Layer by layer, base colour then normal map; then the face's iris, brow/lash and eye-mask
        // textures.
        let mut textures: Vec<(u32, u32)> = character
            .layers
            .iter()
            .enumerate()
            .filter(|(_, l)| l.textures.is_some())
            .flat_map(|(i, _)| {
                [
                    (i as u32, STDGEN_TEXTURE_BASE_COLOR),
                    (i as u32, STDGEN_TEXTURE_NORMAL),
                ]
            })
            .collect();
        let body = body_index(character);
        let face = replaced.as_ref().map(|r| &r.0).or(character.face.as_ref());
        if let Some(f) = face {
            if f.iris.is_some() {
                textures.push((body, STDGEN_TEXTURE_IRIS));
            }
            if f.brow_lash.is_some() {
                textures.push((body, STDGEN_TEXTURE_BROW_LASH));
            }
            if f.eye_mask.is_some() {
                textures.push((body, STDGEN_TEXTURE_EYE_MASK));
            }
        }
        let reason = match face {
            Some(f) => match &f.outcome {
                crate::face::FaceOutcome::Layers(_) => String::new(),
                crate::face::FaceOutcome::Unavailable(r, m) => format!("{r:?}: {m}"),
            },
            None if character.layers.iter().any(|l| l.textures.is_some()) => {
                "no face chart (no body layer, or face layers turned off)".into()
            }
            None => "no textures (stdgen_generate_desc.texture_size is 0)".into(),
        };
        FaceState {
            replaced,
            textures,
            reason: CString::new(reason.replace('\0', " ")).unwrap_or_default(),
        }
    }
}

/// The current face state and the superseded ones, which stay alive until the result is destroyed.
pub(crate) struct FaceStates {
    current: Arc<FaceState>,
    retired: Vec<Arc<FaceState>>,
}

impl stdgen_result {
    pub(crate) fn new(character: Character) -> Self {
        let names = character
            .layers
            .iter()
            .map(|l| CString::new(l.layer.name()).unwrap_or_default())
            .collect();
        let state = Arc::new(FaceState::new(&character, None));
        stdgen_result {
            character,
            names,
            face_states: parking_lot::Mutex::new(FaceStates {
                current: state,
                retired: Vec::new(),
            }),
            face_writer: parking_lot::Mutex::new(()),
            face_names: [c"iris".to_owned(), c"brow_lash".to_owned()],
            pictures: None,
        }
    }

    /// Index of the body layer, or `u32::MAX` when the result has none.
    pub(crate) fn body_index(&self) -> u32 {
        body_index(&self.character)
    }

    /// The current face state (hold the `Arc` while reading; pointers into it stay valid until the
    /// result is destroyed).
    pub(crate) fn face_state(&self) -> Arc<FaceState> {
        Arc::clone(&self.face_states.lock().current)
    }

    /// Makes `state` current, keeping every earlier one alive (views into them stay valid).
    pub(crate) fn push_face_state(&self, state: FaceState) {
        let mut states = self.face_states.lock();
        let old = std::mem::replace(&mut states.current, Arc::new(state));
        states.retired.push(old);
    }

    /// The face of `state`: its replacement, or the character's own.
    pub(crate) fn face<'a>(
        &'a self,
        state: &'a FaceState,
    ) -> Option<&'a crate::pipeline::face::FaceResult> {
        state
            .replaced
            .as_ref()
            .map(|r| &r.0)
            .or(self.character.face.as_ref())
    }

    /// The character as `state` has it (a copy with the replaced face and body texture, only when
    /// external layers were set).
    pub(crate) fn character_with(&self, state: &FaceState) -> std::borrow::Cow<'_, Character> {
        match &state.replaced {
            None => std::borrow::Cow::Borrowed(&self.character),
            Some((face, base_color)) => {
                let mut c = self.character.clone();
                c.face = Some(face.clone());
                if let Some(t) = c
                    .layers
                    .get_mut(self.body_index() as usize)
                    .and_then(|l| l.textures.as_mut())
                {
                    t.base_color = base_color.clone();
                }
                std::borrow::Cow::Owned(c)
            }
        }
    }

    /// The face primitive `which` (`STDGEN_FACE_PRIMITIVE_*`) of `state`, if it has it.
    pub(crate) fn face_primitive<'a>(
        &'a self,
        state: &'a FaceState,
        which: u32,
    ) -> Option<&'a crate::pipeline::face::FacePrimitive> {
        let f = self.face(state)?;
        match which {
            super::STDGEN_FACE_PRIMITIVE_IRIS => f.iris.as_ref(),
            super::STDGEN_FACE_PRIMITIVE_BROW_LASH => f.brow_lash.as_ref(),
            _ => None,
        }
    }

    /// The index in `stdgen_result_texture` order of layer `layer`'s texture of `kind`, or `u32::MAX`.
    pub(crate) fn texture_index(&self, layer: u32, kind: u32) -> u32 {
        texture_index_in(&self.face_state(), layer, kind)
    }

    /// A new handle owning `character` (also for tests that make a character by hand; release it with
    /// `stdgen_result_destroy`).
    #[doc(hidden)]
    pub fn new_handle(character: Character) -> *mut stdgen_result {
        Arc::into_raw(Arc::new(stdgen_result::new(character))) as *mut stdgen_result
    }

    /// The result of a generation from a picture, keeping its intermediate images.
    pub(crate) fn with_pictures(
        character: Character,
        pictures: super::diffusion::PictureImages,
    ) -> stdgen_result {
        let mut r = stdgen_result::new(character);
        r.pictures = Some(pictures);
        r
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

/// The index in `state`'s texture list of layer `layer`'s texture of `kind`, or `u32::MAX`.
pub(crate) fn texture_index_in(state: &FaceState, layer: u32, kind: u32) -> u32 {
    state
        .textures
        .iter()
        .position(|&t| t == (layer, kind))
        .map_or(u32::MAX, |i| i as u32)
}

/// Index of `character`'s body layer, or `u32::MAX` when it has none.
fn body_index(character: &Character) -> u32 {
    character
        .layers
        .iter()
        .position(|l| l.layer == crate::field::Layer::Body)
        .map_or(u32::MAX, |i| i as u32)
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
    // ---- Appended after the first ABI 2 layout: a caller whose struct_size is STDGEN_LAYER_VIEW_SIZE_V2 gets the fields above ----
    /// `vertex_count * 4` floats: the MikkTSpace tangent (xyz, unit length) and the bitangent sign (w, +1
    /// or -1; bitangent = cross(normal, tangent.xyz) * w), glTF's `TANGENT`; NULL when the layer has no
    /// baked textures (`has_textures` = 0).
    pub tangents: *const f32,
    /// `vertex_count` indices: for every vertex, the vertex it was split from at a UV seam (vertices with
    /// one value are one welded vertex); NULL when the layer has no UV atlas (`has_uvs` = 0).
    pub weld: *const u32,
    /// 1 when the layer has baked textures (`base_color_texture`, `normal_texture`, `tangents`), else 0.
    pub has_textures: u32,
    /// Index for `stdgen_result_texture` of the layer's base colour texture, or `STDGEN_NO_TEXTURE`
    /// (`UINT32_MAX`) when it has none.
    pub base_color_texture: u32,
    /// Index for `stdgen_result_texture` of the layer's tangent-space normal map, or `STDGEN_NO_TEXTURE`.
    pub normal_texture: u32,
    /// Zero.
    pub reserved: u32,
}
abi_struct!(stdgen_layer_view, STDGEN_LAYER_VIEW_SIZE_V2, reserved: u32);

/// `stdgen_layer_view.base_color_texture` / `normal_texture` of a layer without that texture.
pub const STDGEN_NO_TEXTURE: u32 = u32::MAX;

/// `stdgen_texture_view.format`: 4 bytes per texel, R, G, B, A (straight alpha).
pub const STDGEN_TEXTURE_FORMAT_RGBA8: u32 = 1;
/// `stdgen_texture_view.format`: 1 byte per texel (masks: `STDGEN_TEXTURE_EYE_MASK`).
pub const STDGEN_TEXTURE_FORMAT_R8: u32 = 2;

/// `stdgen_texture_view.color_space`: sRGB-encoded colour (upload as an `*_SRGB` format).
pub const STDGEN_COLOR_SPACE_SRGB: u32 = 1;
/// `stdgen_texture_view.color_space`: linear data (normal maps, masks: upload as `*_UNORM`).
pub const STDGEN_COLOR_SPACE_LINEAR: u32 = 2;

/// `stdgen_texture_view.kind`: a layer's base colour (RGBA8, sRGB, alpha 255), addressed by the layer's UVs.
pub const STDGEN_TEXTURE_BASE_COLOR: u32 = 1;
/// `stdgen_texture_view.kind`: a layer's tangent-space normal map (RGBA8, linear; x, y, z as
/// `0.5 * v + 0.5` in R, G, B, +Y = the bitangent direction as glTF defines it; alpha 255).
pub const STDGEN_TEXTURE_NORMAL: u32 = 2;
/// `stdgen_texture_view.kind`: the face's iris layer (RGBA8, sRGB, straight alpha; the body's size, on the
/// body's UVs), the texture of the `STDGEN_FACE_PRIMITIVE_IRIS` primitive. Sample it clamped to edge at
/// `uv + stdgen_gaze_offset(...)`.
pub const STDGEN_TEXTURE_IRIS: u32 = 3;
/// `stdgen_texture_view.kind`: the face's brow and lash layer (RGBA8, sRGB, straight alpha; the body's size,
/// on the body's UVs), the texture of the `STDGEN_FACE_PRIMITIVE_BROW_LASH` overlay.
pub const STDGEN_TEXTURE_BROW_LASH: u32 = 4;
/// `stdgen_texture_view.kind`: the face's eye-opening mask (R8, linear; 255 inside an eye opening, lash
/// line included, 0 elsewhere; the body's size, on the body's UVs like the iris texture). A shader can
/// clip the moved iris with it: sample the mask at `uv`, the iris at `uv - offset`.
pub const STDGEN_TEXTURE_EYE_MASK: u32 = 5;

/// A borrowed view of one texture of a result, valid until the result is destroyed. Rows run top to
/// bottom (UV (0, 0) is the first texel of the first row).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_texture_view {
    /// Set by the caller to `sizeof(stdgen_texture_view)` (at least `STDGEN_TEXTURE_VIEW_SIZE_V2`) before
    /// the call; stdgen sets it to the number of bytes it filled.
    pub struct_size: u32,
    /// Width in texels.
    pub width: u32,
    /// Height in texels (rows).
    pub height: u32,
    /// Bytes from the start of one row to the next (at least `width` times the texel size).
    pub row_stride: u32,
    /// `STDGEN_TEXTURE_FORMAT_*`.
    pub format: u32,
    /// `STDGEN_COLOR_SPACE_*`.
    pub color_space: u32,
    /// `STDGEN_TEXTURE_*`: what the texture holds. Later versions add kinds (e.g. face layers): treat an
    /// unknown kind as "not for me", not as an error.
    pub kind: u32,
    /// Index of the layer the texture belongs to (for `stdgen_result_layer`).
    pub layer: u32,
    /// `height * row_stride` bytes.
    pub pixels: *const u8,
}
abi_struct!(stdgen_texture_view, STDGEN_TEXTURE_VIEW_SIZE_V2, pixels: *const u8);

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
            tangents: match layer_tangents(l) {
                Some(t) => t.as_ptr() as *const f32,
                None => std::ptr::null(),
            },
            weld: if has_uvs && m.weld.len() == m.positions.len() {
                m.weld.as_ptr()
            } else {
                std::ptr::null()
            },
            has_textures: l.textures.is_some() as u32,
            base_color_texture: r.texture_index(index, STDGEN_TEXTURE_BASE_COLOR),
            normal_texture: r.texture_index(index, STDGEN_TEXTURE_NORMAL),
            reserved: 0,
        };
        // SAFETY: view holds n bytes (checked by out_size).
        unsafe { write_out(view, v, n) };
        Ok(())
    })
}

/// The tangents of a layer, when it has textures and one tangent per vertex.
pub(crate) fn layer_tangents(l: &crate::pipeline::CharacterLayer) -> Option<&[[f32; 4]]> {
    l.textures
        .as_ref()
        .map(|t| t.tangents.as_slice())
        .filter(|t| t.len() == l.mesh.positions.len())
}

/// Number of textures in `result` (written to `*count`): 2 per layer with textures (base colour and normal
/// map), then the face's iris, brow/lash and eye-mask textures when its eyes were found; 0 for a result
/// generated without `texture_size`. `stdgen_result_set_face_layers` may add the face's three.
///
/// Statuses: OK, NULL_POINTER, INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_texture_count(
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
        unsafe { *count = r.face_state().textures.len() as u32 };
        Ok(())
    })
}

/// Fills `*view` (whose `struct_size` the caller set) with texture `index` of `result` (0 up to
/// `stdgen_result_texture_count`; a layer view's `base_color_texture` and `normal_texture` give its own):
/// its size, row stride, format, colour space, kind, layer and a borrowed pointer to its texels, valid
/// until `stdgen_result_destroy(result)`. Nothing is written on failure.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (index out of range, the message names it and
/// the count), INTERNAL. Thread-safe.
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_texture(
    result: *const stdgen_result,
    index: u32,
    view: *mut stdgen_texture_view,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *view.
        let n = unsafe { out_size(view, "view") }?;
        let state = r.face_state();
        let &(layer, kind) = state.textures.get(index as usize).ok_or_else(|| {
            Failure(
                STDGEN_STATUS_INVALID_ARGUMENT,
                format!(
                    "texture index {index} out of range (the result has {} textures)",
                    state.textures.len()
                ),
            )
        })?;
        let internal = |what: &str| Failure(super::STDGEN_STATUS_INTERNAL, what.into());
        if kind == STDGEN_TEXTURE_EYE_MASK {
            let m = r
                .face(&state)
                .and_then(|f| f.eye_mask.as_ref())
                .ok_or_else(|| internal("eye-mask texture without a face"))?;
            let v = stdgen_texture_view {
                struct_size: 0,
                width: m.width,
                height: m.height,
                row_stride: m.width,
                format: STDGEN_TEXTURE_FORMAT_R8,
                color_space: STDGEN_COLOR_SPACE_LINEAR,
                kind,
                layer,
                pixels: m.texels.as_ptr(),
            };
            // SAFETY: view holds n bytes (checked by out_size).
            unsafe { write_out(view, v, n) };
            return Ok(());
        }
        let (img, color_space) = match kind {
            STDGEN_TEXTURE_IRIS | STDGEN_TEXTURE_BROW_LASH => {
                let which = if kind == STDGEN_TEXTURE_IRIS {
                    super::STDGEN_FACE_PRIMITIVE_IRIS
                } else {
                    super::STDGEN_FACE_PRIMITIVE_BROW_LASH
                };
                let p = r
                    .face_primitive(&state, which)
                    .ok_or_else(|| internal("face texture without its primitive"))?;
                (&p.image, STDGEN_COLOR_SPACE_SRGB)
            }
            _ => {
                let t = r.character.layers[layer as usize]
                    .textures
                    .as_ref()
                    .ok_or_else(|| internal("texture of a layer without textures"))?;
                let replaced = state.replaced.as_ref().filter(|_| layer == r.body_index());
                match kind {
                    STDGEN_TEXTURE_BASE_COLOR => (
                        replaced.map_or(&t.base_color, |(_, b)| b),
                        STDGEN_COLOR_SPACE_SRGB,
                    ),
                    _ => (&t.normal, STDGEN_COLOR_SPACE_LINEAR),
                }
            }
        };
        let v = stdgen_texture_view {
            struct_size: 0,
            width: img.width,
            height: img.height,
            row_stride: img.width * 4,
            format: STDGEN_TEXTURE_FORMAT_RGBA8,
            color_space,
            kind,
            layer,
            pixels: img.rgba.as_ptr(),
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
        let state = r.face_state();
        crate::export::save_glb(&r.character_with(&state), Path::new(p))?;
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
