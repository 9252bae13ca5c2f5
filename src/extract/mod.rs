//! Surface extraction: layer SDFs, the coarse-to-fine proposal and FlexiCubes, on the GPU
//! ([`pipeline`]) and as the same graph on the kernels' CPU references ([`cpu::graph`]).

pub mod cpu;
pub mod dmc_table;
pub mod options;
pub mod pipeline;
pub mod rules;
pub mod split;

pub use options::{
    ExtractOptions, ExtractStats, Extraction, LayerMesh, Progress, Stage, StageTime,
};
pub use pipeline::{extract, preflight};
