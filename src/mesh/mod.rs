//! Triangle meshes as the extraction hands them out, the frame they are handed out in, and what makes them
//! game assets: clean-up ([`clean`]), simplification ([`simplify`]), a UV atlas ([`atlas`]) and levels of detail ([`lod`]).

pub mod atlas;
pub mod clean;
pub mod lod;
pub mod simplify;

/// A triangle mesh in the output frame (glTF: +Y up, the character faces +Z), counter-clockwise front faces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Area-weighted unit vertex normals.
    pub normals: Vec<[f32; 3]>,
    /// Vertex colours, RGBA in [0, 1] (alpha 1), in the field's colour space (the pipeline's `Character`
    /// says which).
    pub colors: Vec<[f32; 4]>,
    /// Triangle vertex indices, three per triangle.
    pub indices: Vec<u32>,
    /// Texture coordinates from the UV atlas ([`atlas::unwrap`]), glTF's convention (`(0, 0)` is the
    /// image's top-left corner, v grows downwards); empty when the mesh has no atlas.
    pub uvs: Vec<[f32; 2]>,
    /// With an atlas, for every render vertex the index of the vertex it was split from in the mesh that
    /// was unwrapped (render vertices with one value are one welded vertex, duplicated at a UV seam); empty
    /// when the mesh has no atlas.
    pub weld: Vec<u32>,
}

impl Mesh {
    /// Axis-aligned bounds `(min, max)`; zeros for an empty mesh.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        if self.positions.is_empty() {
            return ([0.0; 3], [0.0; 3]);
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.positions {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        (lo, hi)
    }

    /// Number of triangles.
    pub fn n_triangles(&self) -> usize {
        self.indices.len() / 3
    }
}

/// Model frame (z up, faces +x) to output frame (glTF: y up, faces +z): `(x, y, z) -> (y, z, x)`.
/// A cyclic permutation of the axes is a rotation, so winding is preserved.
pub fn model_to_output(p: [f32; 3]) -> [f32; 3] {
    [p[1], p[2], p[0]]
}
