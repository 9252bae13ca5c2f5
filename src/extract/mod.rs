//! Surface extraction: layer SDFs, the coarse-to-fine proposal and FlexiCubes.

pub mod grid;
pub mod mesh;
pub mod quality;

pub use grid::GridSpec;
pub use mesh::{Layer, Mesh};
