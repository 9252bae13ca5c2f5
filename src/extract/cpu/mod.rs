//! CPU references of the extraction stage, written to read like the GPU kernels they check.

pub mod flexicubes;
pub mod layer_sdf;
pub mod sparse;
