//! The Vulkan compute runtime: device choice, memory, pipelines from build.rs's SPIR-V, and recorded
//! submissions with per-dispatch GPU timestamps.
//!
//! `unsafe` lives here and in `ffi/` only. Environment:
//! - `STDGEN_DEVICE=<index or name substring>` picks the device (default: discrete > integrated > virtual > CPU).
//! - `STDGEN_VALIDATION=1` enables the Khronos validation layer; every warning/error it emits is counted
//!   ([`Gpu::validation_messages`]) and logged.

mod buffer;
mod command;
pub mod conv;
mod debug;
mod device;
mod external;
mod handout;
mod instance;
mod pipeline;
mod tensor;

/// The kernels build.rs compiled from `shaders/*.wgsl` and the variants it expands from
/// `shaders/templates/` (`kernels::variants`): one module per kernel, one sub-module per entry point.
// An entry point may share its file's name (`layer_sdf::layer_sdf`): the kernel keeps one name everywhere.
#[allow(clippy::module_inception)]
pub mod shaders {
    include!(concat!(env!("OUT_DIR"), "/shaders.rs"));
}

pub use buffer::{Budget, Buffer, BufferSlice, DType};
pub use command::{Recorder, Timings};
pub use device::{Gpu, GpuOptions, MemoryStats, QueueLock};
pub use external::{check_device, DeviceFacts, ExternalDevice, REQUIRED_SUBGROUP_OPS};
pub use handout::{HandedBuffer, HandedImage};
pub use instance::{DeviceChoice, DeviceInfo, DeviceLimits, ValidationCounter};
pub use pipeline::{KernelDef, Pipeline};
pub use tensor::Tensor;
