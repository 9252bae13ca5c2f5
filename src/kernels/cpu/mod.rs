//! CPU references of the WGSL kernels, one module per kernel with the kernel's name.

pub mod brick_samples;
pub mod flexicubes;
pub mod lattice;
pub mod layer_sdf;
pub mod proposal;
pub mod scan;
