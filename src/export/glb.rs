//! GLB (binary glTF 2.0) writer: one node and one mesh per layer, named after the layer, with POSITION,
//! NORMAL, COLOR_0 (unsigned-byte normalised RGBA), TEXCOORD_0 (f32, where the mesh has a UV atlas) and u32
//! indices. A layer with baked textures gets TANGENT and a material of its own (baseColorTexture +
//! normalTexture, embedded PNGs, one trilinear mipmapped sampler) instead of COLOR_0, which glTF would
//! multiply into the texture. A layer's coarser levels of detail are meshes of their own that share its
//! vertex accessors, on nodes outside the scene that the layer's node references with `MSFT_lod` (listed in
//! `extensionsUsed`, not required: a viewer without it shows LOD0). Meshes are expected in the output frame
//! (+Y up, facing +Z, counter-clockwise front faces), which is glTF's own.

use crate::io::write_atomic;
use crate::pipeline::bake::Image;
use crate::{Error, Result};
use gltf::json;
use gltf::json::accessor::{ComponentType, GenericComponentType, Type};
use gltf::json::buffer::Target;
use gltf::json::mesh::{Mode, Semantic};
use gltf::json::validation::{Checked, USize64};
use gltf::json::Index;
use std::path::Path;

/// One named mesh to write.
#[derive(Clone, Copy)]
pub struct GlbMesh<'a> {
    /// Node and mesh name.
    pub name: &'a str,
    /// Positions.
    pub positions: &'a [[f32; 3]],
    /// Unit normals (zero vectors are replaced by +Y so the file stays valid).
    pub normals: &'a [[f32; 3]],
    /// RGBA colours in [0, 1].
    pub colors: &'a [[f32; 4]],
    /// Texture coordinates in [0, 1], glTF's convention (origin at the image's top-left); empty for none.
    pub uvs: &'a [[f32; 2]],
    /// Triangle indices.
    pub indices: &'a [u32],
    /// Baked textures (needs `uvs`), `None` for vertex colours only.
    pub textures: Option<GlbTextures<'a>>,
    /// Further primitives of this mesh, each with its own alpha-tested or blended material.
    pub overlays: &'a [GlbOverlay<'a>],
    /// Coarser levels of detail (LOD1, LOD2, ...), index buffers over this mesh's vertices; each becomes
    /// a mesh of its own (sharing the vertex attributes, material and overlays) on a node outside the
    /// scene, referenced from this mesh's node by the `MSFT_lod` extension.
    pub lods: &'a [GlbLod<'a>],
}

/// One coarser level of a [`GlbMesh`].
#[derive(Clone, Copy)]
pub struct GlbLod<'a> {
    /// Triangle indices into the [`GlbMesh`]'s vertices.
    pub indices: &'a [u32],
    /// The screen coverage below which this level is shown (in (0, 1], decreasing from level to level).
    pub screen_coverage: f32,
}

/// How an overlay's texture alpha is used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OverlayAlpha {
    /// Alpha test at this cutoff (glTF `MASK`).
    Mask(f32),
    /// Alpha blending (glTF `BLEND`).
    Blend,
}

/// An extra primitive of a mesh (the face's iris and brow/lash layers): positions, normals, UVs and
/// triangles, and a texture in its own material (clamp-to-edge sampler).
#[derive(Clone, Copy)]
pub struct GlbOverlay<'a> {
    /// Material and texture name.
    pub name: &'a str,
    /// Positions.
    pub positions: &'a [[f32; 3]],
    /// Unit normals.
    pub normals: &'a [[f32; 3]],
    /// Texture coordinates, one per position.
    pub uvs: &'a [[f32; 2]],
    /// Triangle indices.
    pub indices: &'a [u32],
    /// The texture (sRGB, straight alpha).
    pub image: &'a Image,
    /// Alpha mode.
    pub alpha: OverlayAlpha,
    /// Whether the texture carries `KHR_texture_transform` (offset 0), so an engine can move the
    /// texture by changing the offset (the iris' gaze).
    pub texture_transform: bool,
}

/// A layer's baked textures and the tangents their normal map is expressed in.
#[derive(Clone, Copy)]
pub struct GlbTextures<'a> {
    /// Base colour, sRGB.
    pub base_color: &'a Image,
    /// Tangent-space normal map, linear.
    pub normal: &'a Image,
    /// Per vertex: tangent xyz and bitangent sign w (glTF's TANGENT).
    pub tangents: &'a [[f32; 4]],
}

/// An image as PNG bytes.
pub fn encode_png(img: &Image) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    if img.rgba.len() != img.width as usize * img.height as usize * 4 {
        return Err(Error::internal(format!(
            "image of {}x{} texels has {} bytes",
            img.width,
            img.height,
            img.rgba.len()
        )));
    }
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(
            &img.rgba,
            img.width,
            img.height,
            image::ExtendedColorType::Rgba8,
        )
        .map_err(|e| Error::internal(format!("PNG encoding: {e}")))?;
    Ok(out)
}

fn pad4(buf: &mut Vec<u8>, byte: u8) {
    while buf.len() % 4 != 0 {
        buf.push(byte);
    }
}

/// The binary chunk and the document that describes it, built together.
struct Builder {
    root: json::Root,
    bin: Vec<u8>,
}

impl Builder {
    /// An embedded PNG image of `img` and a texture on `sampler` sampling it.
    fn texture(
        &mut self,
        img: &Image,
        name: String,
        sampler: Index<json::texture::Sampler>,
    ) -> Result<Index<json::Texture>> {
        let png = encode_png(img)?;
        let view = self.view_untargeted(&png);
        let image = self.root.push(json::Image {
            buffer_view: Some(view),
            mime_type: Some(json::image::MimeType("image/png".to_string())),
            name: Some(name.clone()),
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
        Ok(self.root.push(json::Texture {
            name: Some(name),
            sampler: Some(sampler),
            source: image,
            extensions: None,
            extras: Default::default(),
        }))
    }

    /// Appends `bytes` as a buffer view without a target (images).
    fn view_untargeted(&mut self, bytes: &[u8]) -> Index<json::buffer::View> {
        pad4(&mut self.bin, 0);
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: None,
            extensions: None,
            extras: Default::default(),
        })
    }

    /// Appends `bytes` as a buffer view (4-byte aligned) and returns its index.
    fn view(
        &mut self,
        bytes: &[u8],
        target: Target,
        stride: Option<usize>,
    ) -> Index<json::buffer::View> {
        pad4(&mut self.bin, 0);
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: stride.map(json::buffer::Stride),
            name: None,
            target: Some(Checked::Valid(target)),
            extensions: None,
            extras: Default::default(),
        })
    }

    /// An accessor over a whole buffer view.
    #[allow(clippy::too_many_arguments)]
    fn accessor(
        &mut self,
        view: Index<json::buffer::View>,
        count: usize,
        component: ComponentType,
        ty: Type,
        normalized: bool,
        min: Option<json::Value>,
        max: Option<json::Value>,
    ) -> Index<json::Accessor> {
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Checked::Valid(GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Checked::Valid(ty),
            min,
            max,
            name: None,
            normalized,
            sparse: None,
        })
    }
}

/// Bounds of `positions`, after checking every position is finite and every index names one of them
/// (`what` names the mesh in the error).
fn checked_bounds(
    what: &str,
    positions: &[[f32; 3]],
    indices: &[u32],
) -> Result<([f32; 3], [f32; 3])> {
    let n = positions.len();
    if let Some(&bad) = indices.iter().find(|&&i| i as usize >= n) {
        return Err(Error::internal(format!(
            "{what}: index {bad} >= {n} vertices"
        )));
    }
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in positions {
        for a in 0..3 {
            if !p[a].is_finite() {
                return Err(Error::internal(format!(
                    "{what}: non-finite position {p:?}"
                )));
            }
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    Ok((lo, hi))
}

/// The primitive of overlay `o`, with its material.
fn overlay(b: &mut Builder, o: &GlbOverlay<'_>) -> Result<json::mesh::Primitive> {
    let n = o.positions.len();
    if o.normals.len() != n || o.uvs.len() != n || n == 0 || o.indices.is_empty() {
        return Err(Error::internal(format!(
            "overlay '{}': {n} positions, {} normals, {} uvs, {} indices",
            o.name,
            o.normals.len(),
            o.uvs.len(),
            o.indices.len()
        )));
    }
    let (lo, hi) = checked_bounds(&format!("overlay '{}'", o.name), o.positions, o.indices)?;
    if let Some(uv) = o.uvs.iter().find(|uv| !uv.iter().all(|x| x.is_finite())) {
        return Err(Error::internal(format!(
            "overlay '{}': non-finite texture coordinate {uv:?}",
            o.name
        )));
    }
    let normals: Vec<[f32; 3]> = o
        .normals
        .iter()
        .map(|v| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l.is_finite() && l > 1e-12 {
                [v[0] / l, v[1] / l, v[2] / l]
            } else {
                [0.0, 1.0, 0.0]
            }
        })
        .collect();
    let pv = b.view(
        bytemuck::cast_slice(o.positions),
        Target::ArrayBuffer,
        Some(12),
    );
    let nv = b.view(
        bytemuck::cast_slice(&normals),
        Target::ArrayBuffer,
        Some(12),
    );
    let uv = b.view(bytemuck::cast_slice(o.uvs), Target::ArrayBuffer, Some(8));
    let iv = b.view(
        bytemuck::cast_slice(o.indices),
        Target::ElementArrayBuffer,
        None,
    );
    let pos = b.accessor(
        pv,
        n,
        ComponentType::F32,
        Type::Vec3,
        false,
        Some(json::Value::from(lo.to_vec())),
        Some(json::Value::from(hi.to_vec())),
    );
    let nrm = b.accessor(nv, n, ComponentType::F32, Type::Vec3, false, None, None);
    let tex = b.accessor(uv, n, ComponentType::F32, Type::Vec2, false, None, None);
    let idx = b.accessor(
        iv,
        o.indices.len(),
        ComponentType::U32,
        Type::Scalar,
        false,
        None,
        None,
    );
    // Linear, no mipmaps: a layer this sparse would smear its alpha edge into the transparent texels.
    let sampler = b.root.push(json::texture::Sampler {
        mag_filter: Some(Checked::Valid(json::texture::MagFilter::Linear)),
        min_filter: Some(Checked::Valid(json::texture::MinFilter::Linear)),
        name: Some(format!("{} clamp", o.name)),
        wrap_s: Checked::Valid(json::texture::WrappingMode::ClampToEdge),
        wrap_t: Checked::Valid(json::texture::WrappingMode::ClampToEdge),
        extensions: None,
        extras: Default::default(),
    });
    let texture = b.texture(o.image, o.name.to_string(), sampler)?;
    let extensions = o.texture_transform.then(|| {
        let ext = "KHR_texture_transform".to_string();
        if !b.root.extensions_used.contains(&ext) {
            b.root.extensions_used.push(ext);
        }
        json::extensions::texture::Info {
            // gltf-json writes a missing texCoord as null, which the validator refuses: name set 0.
            texture_transform: Some(json::extensions::texture::TextureTransform {
                tex_coord: Some(0),
                ..Default::default()
            }),
            others: Default::default(),
        }
    });
    let (alpha_mode, alpha_cutoff) = match o.alpha {
        OverlayAlpha::Mask(c) => (
            json::material::AlphaMode::Mask,
            Some(json::material::AlphaCutoff(c)),
        ),
        OverlayAlpha::Blend => (json::material::AlphaMode::Blend, None),
    };
    let material = b.root.push(json::Material {
        name: Some(o.name.to_string()),
        alpha_mode: Checked::Valid(alpha_mode),
        alpha_cutoff,
        pbr_metallic_roughness: json::material::PbrMetallicRoughness {
            base_color_texture: Some(json::texture::Info {
                index: texture,
                tex_coord: 0,
                extensions,
                extras: Default::default(),
            }),
            metallic_factor: json::material::StrengthFactor(0.0),
            roughness_factor: json::material::StrengthFactor(0.6),
            ..Default::default()
        },
        ..Default::default()
    });
    let attributes = [
        (Semantic::Positions, pos),
        (Semantic::Normals, nrm),
        (Semantic::TexCoords(0), tex),
    ]
    .into_iter()
    .map(|(s, a)| (Checked::Valid(s), a))
    .collect();
    Ok(json::mesh::Primitive {
        attributes,
        extensions: None,
        extras: Default::default(),
        indices: Some(idx),
        material: Some(material),
        mode: Checked::Valid(Mode::Triangles),
        targets: None,
    })
}

/// Encodes `meshes` as a GLB byte vector. Meshes without triangles are left out (glTF has no empty
/// primitives).
pub fn encode(meshes: &[GlbMesh<'_>]) -> Result<Vec<u8>> {
    let mut b = Builder {
        root: json::Root {
            asset: json::Asset {
                generator: Some(concat!("stdgen ", env!("CARGO_PKG_VERSION")).to_string()),
                version: "2.0".to_string(),
                ..Default::default()
            },
            ..Default::default()
        },
        bin: Vec::new(),
    };
    let mut nodes = Vec::new();
    let mut sampler = None;
    for m in meshes {
        let n = m.positions.len();
        if m.normals.len() != n || m.colors.len() != n {
            return Err(Error::internal(format!(
                "mesh '{}': {} positions, {} normals, {} colours",
                m.name,
                n,
                m.normals.len(),
                m.colors.len()
            )));
        }
        if !m.uvs.is_empty() && m.uvs.len() != n {
            return Err(Error::internal(format!(
                "mesh '{}': {n} positions, {} texture coordinates",
                m.name,
                m.uvs.len()
            )));
        }
        if let Some(uv) = m.uvs.iter().find(|uv| !uv.iter().all(|x| x.is_finite())) {
            return Err(Error::internal(format!(
                "mesh '{}': non-finite texture coordinate {uv:?}",
                m.name
            )));
        }
        if let Some(t) = &m.textures {
            if m.uvs.is_empty() || t.tangents.len() != n {
                return Err(Error::internal(format!(
                    "mesh '{}': textures need texture coordinates and a tangent per vertex ({n} positions, {} uvs, {} tangents)",
                    m.name,
                    m.uvs.len(),
                    t.tangents.len()
                )));
            }
        }
        if m.indices.is_empty() || n == 0 {
            continue;
        }
        let (lo, hi) = checked_bounds(&format!("mesh '{}'", m.name), m.positions, m.indices)?;
        let normals: Vec<[f32; 3]> = m
            .normals
            .iter()
            .map(|v| {
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if l.is_finite() && l > 1e-12 {
                    [v[0] / l, v[1] / l, v[2] / l]
                } else {
                    [0.0, 1.0, 0.0]
                }
            })
            .collect();
        let colors: Vec<[u8; 4]> = m
            .colors
            .iter()
            .map(|c| c.map(|x| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
            .collect();
        let pos_view = b.view(
            bytemuck::cast_slice(m.positions),
            Target::ArrayBuffer,
            Some(12),
        );
        let nrm_view = b.view(
            bytemuck::cast_slice(&normals),
            Target::ArrayBuffer,
            Some(12),
        );
        // A textured primitive has no COLOR_0: glTF multiplies it into the base colour texture.
        let col_view = m
            .textures
            .is_none()
            .then(|| b.view(bytemuck::cast_slice(&colors), Target::ArrayBuffer, Some(4)));
        let idx_view = b.view(
            bytemuck::cast_slice(m.indices),
            Target::ElementArrayBuffer,
            None,
        );
        let pos = b.accessor(
            pos_view,
            n,
            ComponentType::F32,
            Type::Vec3,
            false,
            Some(json::Value::from(lo.to_vec())),
            Some(json::Value::from(hi.to_vec())),
        );
        let nrm = b.accessor(
            nrm_view,
            n,
            ComponentType::F32,
            Type::Vec3,
            false,
            None,
            None,
        );
        let col =
            col_view.map(|v| b.accessor(v, n, ComponentType::U8, Type::Vec4, true, None, None));
        let idx = b.accessor(
            idx_view,
            m.indices.len(),
            ComponentType::U32,
            Type::Scalar,
            false,
            None,
            None,
        );
        let mut attributes = vec![(Semantic::Positions, pos), (Semantic::Normals, nrm)];
        if let Some(col) = col {
            attributes.push((Semantic::Colors(0), col));
        }
        if !m.uvs.is_empty() {
            let uv_view = b.view(bytemuck::cast_slice(m.uvs), Target::ArrayBuffer, Some(8));
            let uv = b.accessor(
                uv_view,
                n,
                ComponentType::F32,
                Type::Vec2,
                false,
                None,
                None,
            );
            attributes.push((Semantic::TexCoords(0), uv));
        }
        let mut material = None;
        if let Some(t) = &m.textures {
            let tangents: Vec<[f32; 4]> = t
                .tangents
                .iter()
                .map(|v| {
                    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    let w = if v[3] < 0.0 { -1.0 } else { 1.0 };
                    if l.is_finite() && l > 1e-12 {
                        [v[0] / l, v[1] / l, v[2] / l, w]
                    } else {
                        [1.0, 0.0, 0.0, w]
                    }
                })
                .collect();
            let tan_view = b.view(
                bytemuck::cast_slice(&tangents),
                Target::ArrayBuffer,
                Some(16),
            );
            let tan = b.accessor(
                tan_view,
                n,
                ComponentType::F32,
                Type::Vec4,
                false,
                None,
                None,
            );
            attributes.push((Semantic::Tangents, tan));
            let smp = *sampler.get_or_insert_with(|| {
                b.root.push(json::texture::Sampler {
                    mag_filter: Some(Checked::Valid(json::texture::MagFilter::Linear)),
                    min_filter: Some(Checked::Valid(json::texture::MinFilter::LinearMipmapLinear)),
                    name: Some("trilinear".to_string()),
                    wrap_s: Checked::Valid(json::texture::WrappingMode::ClampToEdge),
                    wrap_t: Checked::Valid(json::texture::WrappingMode::ClampToEdge),
                    extensions: None,
                    extras: Default::default(),
                })
            });
            let base = b.texture(t.base_color, format!("{} base colour", m.name), smp)?;
            let normal = b.texture(t.normal, format!("{} normal", m.name), smp)?;
            material = Some(b.root.push(json::Material {
                name: Some(m.name.to_string()),
                pbr_metallic_roughness: json::material::PbrMetallicRoughness {
                    base_color_texture: Some(json::texture::Info {
                        index: base,
                        tex_coord: 0,
                        extensions: None,
                        extras: Default::default(),
                    }),
                    metallic_factor: json::material::StrengthFactor(0.0),
                    roughness_factor: json::material::StrengthFactor(0.8),
                    ..Default::default()
                },
                normal_texture: Some(json::material::NormalTexture {
                    index: normal,
                    scale: 1.0,
                    tex_coord: 0,
                    extensions: None,
                    extras: Default::default(),
                }),
                ..Default::default()
            }));
        }
        let attributes = attributes
            .into_iter()
            .map(|(s, a)| (Checked::Valid(s), a))
            .collect();
        let mut primitives = vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: Default::default(),
            indices: Some(idx),
            material,
            mode: Checked::Valid(Mode::Triangles),
            targets: None,
        }];
        for o in m.overlays {
            primitives.push(overlay(&mut b, o)?);
        }
        let lod_nodes = lods(&mut b, m, &primitives)?;
        let mesh = b.root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some(m.name.to_string()),
            primitives,
            weights: None,
        });
        let mut node = json::Node {
            mesh: Some(mesh),
            name: Some(m.name.to_string()),
            ..Default::default()
        };
        if !lod_nodes.is_empty() {
            // MSFT_lod: `ids` on the base node, one screen coverage per level (base included) in its
            // extras; the last is the coverage below which the object is culled (0: never).
            let mut coverage: Vec<f32> = m.lods.iter().map(|l| l.screen_coverage).collect();
            coverage.push(0.0);
            let ids: Vec<u32> = lod_nodes.iter().map(|n| n.value() as u32).collect();
            let mut others = serde_json::Map::new();
            others.insert(MSFT_LOD.to_string(), serde_json::json!({ "ids": ids }));
            node.extensions = Some(json::extensions::scene::Node { others });
            let extras = serde_json::json!({ "MSFT_screencoverage": coverage });
            node.extras = Some(
                serde_json::value::to_raw_value(&extras)
                    .map_err(|e| Error::internal(format!("glTF extras: {e}")))?,
            );
            let ext = MSFT_LOD.to_string();
            if !b.root.extensions_used.contains(&ext) {
                b.root.extensions_used.push(ext);
            }
        }
        nodes.push(b.root.push(node));
    }
    pad4(&mut b.bin, 0);
    let scene = b.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("character".to_string()),
        nodes,
    });
    b.root.scene = Some(scene);
    if !b.bin.is_empty() {
        let len = b.bin.len();
        b.root.push(json::Buffer {
            byte_length: USize64::from(len),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
    }
    let mut text = b
        .root
        .to_vec()
        .map_err(|e| Error::internal(format!("glTF JSON: {e}")))?;
    pad4(&mut text, b' ');
    let total = 12 + 8 + text.len() + if b.bin.is_empty() { 0 } else { 8 + b.bin.len() };
    let total32 = u32::try_from(total)
        .map_err(|_| Error::OverBudget(format!("GLB of {total} bytes exceeds 4 GiB")))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: total32,
        },
        json: text.into(),
        bin: (!b.bin.is_empty()).then(|| b.bin.into()),
    };
    glb.to_vec()
        .map_err(|e| Error::internal(format!("GLB container: {e}")))
}

/// The glTF extension that references a node's coarser levels.
pub const MSFT_LOD: &str = "MSFT_lod";

/// The nodes (outside the scene) of `m`'s coarser levels: each level's mesh has `primitives` (the base
/// mesh's, so the same vertex attributes, material and overlays) with the first primitive's indices
/// replaced by the level's. Errors name the level whose index is out of range or whose coverages do not
/// decrease.
fn lods(
    b: &mut Builder,
    m: &GlbMesh<'_>,
    primitives: &[json::mesh::Primitive],
) -> Result<Vec<Index<json::Node>>> {
    let mut out = Vec::with_capacity(m.lods.len());
    let mut prev = f32::INFINITY;
    for (k, l) in m.lods.iter().enumerate() {
        let what = format!("mesh '{}' LOD {}", m.name, k + 1);
        if l.indices.is_empty() || l.indices.len() % 3 != 0 {
            return Err(Error::internal(format!(
                "{what}: {} indices (a positive multiple of 3 is needed)",
                l.indices.len()
            )));
        }
        checked_bounds(&what, m.positions, l.indices)?;
        if !(l.screen_coverage > 0.0 && l.screen_coverage <= 1.0 && l.screen_coverage < prev) {
            return Err(Error::internal(format!(
                "{what}: screen coverage {} is not in (0, 1] and below the previous level's {prev}",
                l.screen_coverage
            )));
        }
        prev = l.screen_coverage;
        let view = b.view(
            bytemuck::cast_slice(l.indices),
            Target::ElementArrayBuffer,
            None,
        );
        let idx = b.accessor(
            view,
            l.indices.len(),
            ComponentType::U32,
            Type::Scalar,
            false,
            None,
            None,
        );
        let mut prims = primitives.to_vec();
        prims[0].indices = Some(idx);
        let name = format!("{}_lod{}", m.name, k + 1);
        let mesh = b.root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some(name.clone()),
            primitives: prims,
            weights: None,
        });
        out.push(b.root.push(json::Node {
            mesh: Some(mesh),
            name: Some(name),
            ..Default::default()
        }));
    }
    Ok(out)
}

/// Writes `meshes` to `path` atomically (a temporary file renamed into place), so a failure never leaves
/// a partial file behind.
pub fn write(path: &Path, meshes: &[GlbMesh<'_>]) -> Result<()> {
    let bytes = encode(meshes)?;
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glb_reads_back_with_the_gltf_crate() {
        let m = GlbMesh {
            name: "body",
            positions: &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            normals: &[[0.0, 0.0, 2.0]; 3],
            colors: &[[1.0, 0.5, 0.0, 1.0]; 3],
            uvs: &[[0.0, 0.0], [1.0, 0.0], [0.25, 1.0]],
            indices: &[0, 1, 2],
            textures: None,
            overlays: &[],
            lods: &[],
        };
        let b = encode(&[m]).unwrap();
        assert_eq!(&b[0..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize,
            b.len()
        );
        let g = gltf::Gltf::from_slice(&b).unwrap();
        let blob = g.blob.as_deref().unwrap();
        let mesh = g.document.meshes().next().unwrap();
        assert_eq!(mesh.name(), Some("body"));
        assert_eq!(g.document.nodes().next().unwrap().name(), Some("body"));
        let prim = mesh.primitives().next().unwrap();
        let reader = prim.reader(|_| Some(blob));
        let pos: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
        assert_eq!(pos, m.positions);
        let nrm: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
        assert_eq!(nrm, vec![[0.0, 0.0, 1.0]; 3], "normals are unit length");
        let col: Vec<[u8; 4]> = reader.read_colors(0).unwrap().into_rgba_u8().collect();
        assert_eq!(col, vec![[255, 128, 0, 255]; 3]);
        let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
        assert_eq!(idx, m.indices);
        let uv: Vec<[f32; 2]> = reader.read_tex_coords(0).unwrap().into_f32().collect();
        assert_eq!(uv, m.uvs);
        assert_eq!(prim.bounding_box().max, [1.0, 1.0, 0.0]);
    }

    #[test]
    fn out_of_range_index_is_an_error() {
        let m = GlbMesh {
            name: "x",
            positions: &[[0.0; 3]],
            normals: &[[0.0; 3]],
            colors: &[[0.0; 4]],
            uvs: &[],
            indices: &[0, 0, 5],
            textures: None,
            overlays: &[],
            lods: &[],
        };
        assert!(encode(&[m]).is_err());
    }
}
