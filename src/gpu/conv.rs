//! Pure mappings between Vulkan values and stdgen's.

use crate::Error;
use ash::vk;

/// Maps a failed Vulkan call to an [`Error`], naming the call.
pub fn map_err(call: &str, r: vk::Result) -> Error {
    match r {
        vk::Result::ERROR_OUT_OF_HOST_MEMORY | vk::Result::ERROR_OUT_OF_DEVICE_MEMORY => {
            Error::OutOfMemory(format!("{call}: {r:?}"))
        }
        vk::Result::ERROR_DEVICE_LOST => Error::DeviceLost(format!("{call}: {r:?}")),
        vk::Result::ERROR_INCOMPATIBLE_DRIVER | vk::Result::ERROR_INITIALIZATION_FAILED => {
            Error::NoDevice(format!("{call}: {r:?}"))
        }
        _ => Error::Vulkan(format!("{call}: {r:?}")),
    }
}

/// Extension trait: `.vk("vkCallName")?` on ash results.
pub trait VkResultExt<T> {
    /// Converts a Vulkan error into an [`Error`] that names `call`.
    fn vk(self, call: &str) -> Result<T, Error>;
}

impl<T> VkResultExt<T> for Result<T, vk::Result> {
    fn vk(self, call: &str) -> Result<T, Error> {
        self.map_err(|r| map_err(call, r))
    }
}

/// Name of a physical device type.
pub fn device_type_name(t: vk::PhysicalDeviceType) -> &'static str {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual",
        vk::PhysicalDeviceType::CPU => "cpu",
        _ => "other",
    }
}

/// Preference rank of a device type: discrete > integrated > virtual > CPU > other.
pub fn device_type_rank(t: vk::PhysicalDeviceType) -> u32 {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

/// Formats a Vulkan packed version as `major.minor.patch`.
pub fn version_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}
