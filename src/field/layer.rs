//! The layers of a character, as the reference code's extraction levels.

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
    /// This is the `layer_sdf` kernel's rule, so the layers and the extraction cannot disagree.
    pub fn keeps(self, class: usize) -> bool {
        crate::kernels::cpu::layer_sdf::keeps(self.level(), class)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::{CLASS_BODY, CLASS_CLOTH, CLASS_FACE, CLASS_HAIR};

    #[test]
    fn layers_keep_the_classes_of_design_md() {
        let kept = |l: Layer| (0..4).filter(|&c| l.keeps(c)).collect::<Vec<_>>();
        assert_eq!(kept(Layer::Whole), [0, 1, 2, 3]);
        assert_eq!(kept(Layer::NoHair), [CLASS_FACE, CLASS_BODY, CLASS_CLOTH]);
        assert_eq!(kept(Layer::Body), [CLASS_FACE, CLASS_BODY]);
        assert_eq!(kept(Layer::Cloth), [CLASS_CLOTH]);
        assert_eq!(kept(Layer::Hair), [CLASS_HAIR]);
    }
}
