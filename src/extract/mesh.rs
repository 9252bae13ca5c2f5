//! Triangle meshes as the extraction hands them out.

/// Which layer a mesh is, as the reference code's extraction level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum Layer {
    /// Level 0: the holistic character (every class).
    Whole = 0,
    /// Level 1: everything but hair.
    NoHair = 1,
    /// Level 2: the bare body (skin classes only).
    Body = 2,
    /// Level 3: cloth only (a hollow shell).
    Cloth = 3,
    /// Level 4: hair only.
    Hair = 4,
}

impl Layer {
    /// All layers in level order.
    pub const ALL: [Layer; 5] = [
        Layer::Whole,
        Layer::NoHair,
        Layer::Body,
        Layer::Cloth,
        Layer::Hair,
    ];
    /// The layers shipped by default.
    pub const DEFAULT: [Layer; 3] = [Layer::Body, Layer::Cloth, Layer::Hair];

    /// The reference code's level number.
    pub fn level(self) -> u32 {
        self as u32
    }

    /// Layer from its level number.
    pub fn from_level(level: u32) -> Option<Layer> {
        Layer::ALL.get(level as usize).copied()
    }

    /// The mesh/node name used in files and the C ABI.
    pub fn name(self) -> &'static str {
        match self {
            Layer::Whole => "whole",
            Layer::NoHair => "nohair",
            Layer::Body => "body",
            Layer::Cloth => "cloth",
            Layer::Hair => "hair",
        }
    }

    /// Layer from its name.
    pub fn from_name(name: &str) -> Option<Layer> {
        Layer::ALL.iter().copied().find(|l| l.name() == name)
    }

    /// Whether the layer keeps semantic class `class`.
    pub fn keeps(self, class: usize) -> bool {
        match self {
            Layer::Whole => true,
            Layer::NoHair => class != crate::field::CLASS_HAIR,
            Layer::Body => class == crate::field::CLASS_FACE || class == crate::field::CLASS_BODY,
            Layer::Cloth => class == crate::field::CLASS_CLOTH,
            Layer::Hair => class == crate::field::CLASS_HAIR,
        }
    }
}

/// A triangle mesh in the output frame (glTF: +Y up, the character faces +Z), counter-clockwise front faces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Area-weighted unit vertex normals.
    pub normals: Vec<[f32; 3]>,
    /// Vertex colours, RGBA in [0, 1] (alpha 1).
    pub colors: Vec<[f32; 4]>,
    /// Triangle vertex indices, three per triangle.
    pub indices: Vec<u32>,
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
