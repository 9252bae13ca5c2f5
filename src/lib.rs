//! stdgen: pictures of an anime-style character in, a layered 3D character out.
//!
//! The pipeline (see `DESIGN.md` of the project) runs every numeric stage as Vulkan compute:
//! a semantic field ([`field`]) is turned into per-layer signed distance fields and extracted with
//! FlexiCubes ([`extract`]), then handed to the engine as borrowed views through the C ABI ([`ffi`])
//! or written as GLB ([`export`]).

/// cbindgen:ignore
pub mod error;
/// cbindgen:ignore
pub mod export;
/// cbindgen:ignore
pub mod extract;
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
