//! CPU references of the WGSL kernels, one module per kernel with the kernel's name.

pub mod scan;
