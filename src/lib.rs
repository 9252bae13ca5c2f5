//! stdgen: pictures of an anime-style character in, a layered 3D character out.
//!
//! The pipeline (see `DESIGN.md` of the project) runs every numeric stage as Vulkan compute:
//! a semantic field ([`field`]) is turned into per-layer signed distance fields and extracted with
//! FlexiCubes ([`extract`]), then handed to the engine as borrowed views through the C ABI ([`ffi`])
//! or written as GLB ([`export`]).

pub mod character;
pub mod error;
pub mod export;
pub mod extract;
pub mod ffi;
pub mod field;
pub mod gpu;
pub mod kernels;
pub mod log;
pub mod nn;

pub use error::{Error, Result};
