//! Surface extraction: layer SDFs, the coarse-to-fine proposal and FlexiCubes.

pub mod cpu;
pub mod dmc_table;
pub mod quality;

pub mod pipeline;
pub mod rules;
