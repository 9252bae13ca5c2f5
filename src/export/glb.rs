//! GLB (binary glTF 2.0) writer: one node and one mesh per layer, named after the layer, with POSITION,
//! NORMAL, COLOR_0 (unsigned-byte normalised RGBA), TEXCOORD_0 (f32, where the mesh has a UV atlas) and u32
//! indices. Meshes are expected in the output frame
//! (+Y up, facing +Z, counter-clockwise front faces), which is glTF's own.

use crate::io::write_atomic;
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
        if m.indices.is_empty() || n == 0 {
            continue;
        }
        if let Some(&bad) = m.indices.iter().find(|&&i| i as usize >= n) {
            return Err(Error::internal(format!(
                "mesh '{}': index {bad} >= {n} vertices",
                m.name
            )));
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in m.positions {
            for a in 0..3 {
                if !p[a].is_finite() {
                    return Err(Error::internal(format!(
                        "mesh '{}': non-finite position {p:?}",
                        m.name
                    )));
                }
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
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
        let col_view = b.view(bytemuck::cast_slice(&colors), Target::ArrayBuffer, Some(4));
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
        let col = b.accessor(col_view, n, ComponentType::U8, Type::Vec4, true, None, None);
        let idx = b.accessor(
            idx_view,
            m.indices.len(),
            ComponentType::U32,
            Type::Scalar,
            false,
            None,
            None,
        );
        let mut attributes = vec![
            (Semantic::Positions, pos),
            (Semantic::Normals, nrm),
            (Semantic::Colors(0), col),
        ];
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
        let attributes = attributes
            .into_iter()
            .map(|(s, a)| (Checked::Valid(s), a))
            .collect();
        let mesh = b.root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some(m.name.to_string()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                extensions: None,
                extras: Default::default(),
                indices: Some(idx),
                material: None,
                mode: Checked::Valid(Mode::Triangles),
                targets: None,
            }],
            weights: None,
        });
        nodes.push(b.root.push(json::Node {
            mesh: Some(mesh),
            name: Some(m.name.to_string()),
            ..Default::default()
        }));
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
        };
        assert!(encode(&[m]).is_err());
    }
}
