//! Surface extraction: layer SDFs, the coarse-to-fine proposal and FlexiCubes.

pub mod cpu;
pub mod dmc_table;
pub mod grid;
pub mod mesh;
pub mod quality;

pub use grid::GridSpec;
pub use mesh::{Layer, Mesh};
pub mod pipeline;
pub mod rules;
