//! stdgen: pictures of an anime-style character in, a layered 3D character out.
//!
//! The pipeline (see `DESIGN.md` of the project) runs every numeric stage as Vulkan compute: six views go
//! through the S-LRM network ([`nn`]) to a semantic field ([`field`]), whose per-layer signed distance
//! fields are extracted with FlexiCubes ([`extract`]); [`pipeline`] joins the two and hands the layered
//! character to the engine as borrowed views through the C ABI ([`ffi`]) or writes it as GLB ([`export`]).
//!
//! # Layers
//! Modules form layers; each imports only from the layers below it (`tests/architecture.rs` checks every
//! `crate::` path in `src/` against this list, and that no two files import each other, even indirectly):
//!
//! 1. [`error`]: the error type and its mapping to status codes.
//! 2. [`log`], [`io`]: the log sink; memory-mapped files and atomic writes.
//! 3. [`gpu`]: the Vulkan runtime: device, memory, pipelines, recorded submissions, the device `Tensor`.
//! 4. [`kernels`]: the host side of each WGSL kernel and its CPU reference, and the vocabulary the kernels
//!    share (the field sample layout, semantic classes, activations, kernel families).
//! 5. [`field`], [`mesh`] and [`face`]: the field traits, `GridSpec`, the layer kinds and every field source
//!    (the analytic reference character, the grid replay, the triplane field adapter) and the CPU renderer;
//!    triangle meshes and their output frame; the face's layers and gaze contract from a front image.
//! 6. [`nn`] and [`extract`], side by side (neither imports the other): the network, and the surface
//!    extraction.
//! 7. [`pipeline`]: generation from a field or from views, and `trace`.
//! 8. [`export`]: files for engines.
//! 9. [`ffi`]: the C ABI (and the `stdgen` binary, a separate crate on top).

// Every unsafe operation sits in its own `unsafe` block with a `// SAFETY:` line saying why it holds, also
// inside `unsafe fn` (only gpu/, ffi/ and io.rs have any: tests/architecture.rs).
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(clippy::undocumented_unsafe_blocks)]

/// cbindgen:ignore
pub mod error;
/// cbindgen:ignore
pub mod export;
/// cbindgen:ignore
pub mod extract;
/// cbindgen:ignore
pub mod face;
pub mod ffi;
/// cbindgen:ignore
pub mod field;
/// cbindgen:ignore
pub mod gpu;
/// cbindgen:ignore
pub mod io;
/// cbindgen:ignore
pub mod kernels;
/// cbindgen:ignore
pub mod log;
/// cbindgen:ignore
pub mod mesh;
/// cbindgen:ignore
pub mod nn;
/// cbindgen:ignore
pub mod pipeline;

pub use error::{Error, Result};
