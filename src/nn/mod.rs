//! The S-LRM network: model configuration and state_dict layout, PyTorch checkpoint reading, safetensors
//! weights and the `.pth` -> safetensors converter, input views and cameras; the network in named stages on
//! the GPU ([`encoder`], [`transformer`], [`decoder`], joined by [`model`]) over weights loaded once for
//! both graphs ([`load`]), and its CPU reference graph ([`reference`]).

pub mod cameras;
pub mod config;
pub mod convert;
pub mod decoder;
mod device;
pub mod diffusion;
pub mod encoder;
pub mod image;
pub mod load;
pub mod model;
pub mod pth;
pub mod reference;
pub mod trace;
pub mod transformer;
pub mod weights;

pub use load::Branch;
pub use trace::{Trace, TraceTensor};
