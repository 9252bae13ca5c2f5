//! CPU references of the extraction stage: the dense reference implementations the golden data checks
//! ([`dense_flexicubes`], [`dense_layer_sdf`]), and the GPU extraction graph run on the kernels' CPU
//! references ([`graph`]).

pub mod dense_flexicubes;
pub mod dense_layer_sdf;
pub mod graph;
