//! CPU references of the WGSL kernels, one module per kernel with the kernel's name.
//!
//! Entry points loop over their thread index and index the arrays with it, as the WGSL does (clippy's
//! iterator rewrite would hide the correspondence).

pub mod activation;
pub mod add;
pub mod attention;
#[allow(clippy::needless_range_loop)]
pub mod brick_samples;
pub mod conv2d;
pub mod conv_transpose;
pub mod ddim_step;
#[allow(clippy::needless_range_loop)]
pub mod decoder_out;
#[allow(clippy::needless_range_loop)]
pub mod field_points;
#[allow(clippy::needless_range_loop)]
pub mod flexicubes;
pub mod geglu;
pub mod grid_field;
pub mod group_norm;
#[allow(clippy::needless_range_loop)]
pub mod jump_flood;
pub mod lattice;
#[allow(clippy::needless_range_loop)]
pub mod layer_sdf;
pub mod layernorm;
pub mod matmul;
pub mod patch_embed;
pub mod pos_resize;
#[allow(clippy::needless_range_loop)]
pub mod proposal;
#[allow(clippy::needless_range_loop)]
pub mod push_pull;
pub mod reference_character;
pub mod scan;
pub mod strided_copy;
#[allow(clippy::needless_range_loop)]
pub mod texture_bake;
pub mod timestep_embedding;
pub mod triplane_sample;
pub mod unary;
pub mod upsample_nearest;
pub mod view_depth;
pub mod view_render;
