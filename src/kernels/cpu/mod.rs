//! CPU references of the WGSL kernels, one module per kernel with the kernel's name.

pub mod activation;
pub mod attention;
pub mod matmul;
pub mod scan;
