//! Neural-network side of the S-LRM: the model configuration and its state_dict layout, PyTorch checkpoint
//! reading, safetensors weights and the `.pth` -> safetensors converter, input views and cameras, and the
//! CPU reference graph of the model.

pub mod cameras;
pub mod config;
pub mod convert;
pub mod gpu_field;
pub mod image;
pub mod model;
pub mod pth;
pub mod reference;
pub mod trace;
pub mod weights;
