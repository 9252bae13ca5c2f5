//! Files for engines: GLB with one named node and mesh per layer (and its material, with baked textures).

pub mod glb;

use crate::pipeline::Character;
use crate::Result;
use glb::GlbMesh;
use std::path::Path;

fn meshes(c: &Character) -> Vec<GlbMesh<'_>> {
    c.layers
        .iter()
        .map(|l| GlbMesh {
            name: l.layer.name(),
            positions: &l.mesh.positions,
            normals: &l.mesh.normals,
            colors: &l.mesh.colors,
            uvs: &l.mesh.uvs,
            indices: &l.mesh.indices,
            textures: l.textures.as_ref().map(|t| glb::GlbTextures {
                base_color: &t.base_color,
                normal: &t.normal,
                tangents: &t.tangents,
            }),
        })
        .collect()
}

/// Encodes `c` as GLB (one node/mesh per non-empty layer).
pub fn to_glb(c: &Character) -> Result<Vec<u8>> {
    glb::encode(&meshes(c))
}

/// Writes `c` as GLB to `path` (atomically: no partial file on failure).
pub fn save_glb(c: &Character, path: &Path) -> Result<()> {
    glb::write(path, &meshes(c))
}
