//! The layers of a character, as the reference code's extraction levels.

use crate::kernels::{CLASS_BODY, CLASS_CLOTH, CLASS_FACE, CLASS_HAIR};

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
            Layer::NoHair => class != CLASS_HAIR,
            Layer::Body => class == CLASS_FACE || class == CLASS_BODY,
            Layer::Cloth => class == CLASS_CLOTH,
            Layer::Hair => class == CLASS_HAIR,
        }
    }
}
