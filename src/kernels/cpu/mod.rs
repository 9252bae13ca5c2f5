//! CPU references of the WGSL kernels, one module per kernel with the kernel's name.

pub mod activation;
pub mod add;
pub mod attention;
pub mod conv_transpose;
pub mod layernorm;
pub mod matmul;
pub mod patch_embed;
pub mod pos_resize;
pub mod scan;
pub mod triplane_sample;
pub mod unary;
