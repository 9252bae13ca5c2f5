//! Debug names on Vulkan objects (`VK_EXT_debug_utils`), so validation messages and captures say which
//! kernel, buffer or submission they are about.

use ash::vk;

/// The device-level debug-utils functions, when the instance has the extension.
pub(crate) struct DebugNames {
    device: Option<ash::ext::debug_utils::Device>,
}

impl DebugNames {
    /// Names for objects of `device` (no-op when `instance` lacks `VK_EXT_debug_utils`).
    pub(crate) fn new(
        instance: &ash::Instance,
        debug_utils: Option<&ash::ext::debug_utils::Instance>,
        device: &ash::Device,
    ) -> DebugNames {
        DebugNames {
            device: debug_utils.map(|_| ash::ext::debug_utils::Device::new(instance, device)),
        }
    }

    /// Gives a Vulkan object a debug name. Best effort: a name that cannot be set is skipped.
    pub(crate) fn set<H: vk::Handle>(&self, handle: H, name: &str) {
        let Some(du) = &self.device else {
            return;
        };
        let Ok(cname) = std::ffi::CString::new(name.replace('\0', " ")) else {
            return;
        };
        let info = vk::DebugUtilsObjectNameInfoEXT::default()
            .object_handle(handle)
            .object_name(&cname);
        // SAFETY: the handle belongs to the device these functions were loaded for; the name outlives the
        // call.
        let _ = unsafe { du.set_debug_utils_object_name(&info) };
    }
}
