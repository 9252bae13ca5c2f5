//! Neural-network side of the S-LRM: the model configuration and its state_dict layout, PyTorch checkpoint
//! reading, safetensors weights and the `.pth` -> safetensors converter.

pub mod cameras;
pub mod config;
pub mod convert;
pub mod image;
pub mod pth;
pub mod tensor;
pub mod weights;
