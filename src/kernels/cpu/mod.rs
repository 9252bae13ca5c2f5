//! CPU references of the WGSL kernels, one module per kernel with the kernel's name.
//!
//! Entry points loop over their thread index and index the arrays with it, as the WGSL does (clippy's
//! iterator rewrite would hide the correspondence).

#[allow(clippy::needless_range_loop)]
pub mod brick_samples;
#[allow(clippy::needless_range_loop)]
pub mod flexicubes;
pub mod lattice;
#[allow(clippy::needless_range_loop)]
pub mod layer_sdf;
#[allow(clippy::needless_range_loop)]
pub mod proposal;
pub mod scan;
