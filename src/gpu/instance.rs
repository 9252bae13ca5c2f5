//! Vulkan loader, instance, validation layer and debug messenger, and the list of devices.

use super::conv::{self, VkResultExt};
use crate::{Error, Result};
use ash::vk;
use std::ffi::{c_void, CStr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// Counts of validation-layer messages seen by one instance (shared with the debug callback).
#[derive(Debug, Default)]
pub struct ValidationCounter {
    errors: AtomicU64,
    warnings: AtomicU64,
}

impl ValidationCounter {
    /// WARNING and ERROR messages of the VALIDATION and PERFORMANCE types seen so far.
    pub fn count(&self) -> u64 {
        self.errors.load(Ordering::Relaxed) + self.warnings.load(Ordering::Relaxed)
    }

    /// ERROR messages seen so far.
    pub fn errors(&self) -> u64 {
        self.errors.load(Ordering::Relaxed)
    }
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // Never unwind out of an `extern "system"` callback: everything here is infallible.
    let relevant_type = types.intersects(
        vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
            | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
    );
    let is_error = severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR);
    let is_warning = severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING);
    if !(relevant_type && (is_error || is_warning)) {
        return vk::FALSE;
    }
    // SAFETY: `user` is the `ValidationCounter` kept alive by `Instance` for the messenger's lifetime.
    let counter = unsafe { &*(user as *const ValidationCounter) };
    if is_error {
        counter.errors.fetch_add(1, Ordering::Relaxed);
    } else {
        counter.warnings.fetch_add(1, Ordering::Relaxed);
    }
    // SAFETY: the layer passes a valid callback-data struct whose message is a NUL-terminated string.
    let msg = unsafe {
        if data.is_null() || (*data).p_message.is_null() {
            "(no message)".into()
        } else {
            CStr::from_ptr((*data).p_message).to_string_lossy()
        }
    };
    let level = if is_error { "error" } else { "warning" };
    crate::log!(Warn, "vulkan validation {level}: {msg}");
    if std::env::var_os("STDGEN_VALIDATION_STDERR").is_some() {
        eprintln!("vulkan validation {level}: {msg}");
    }
    vk::FALSE
}

/// The loader, the instance and (optionally) the validation messenger.
pub struct Instance {
    // The loader library must stay loaded while the instance lives.
    _entry: ash::Entry,
    pub(crate) raw: ash::Instance,
    pub(crate) debug_utils: Option<ash::ext::debug_utils::Instance>,
    messenger: vk::DebugUtilsMessengerEXT,
    pub(crate) validation: Arc<ValidationCounter>,
    pub(crate) validation_enabled: bool,
    /// Whether stdgen created the instance (false: an engine's, never destroyed here).
    owned: bool,
}

/// The messenger settings stdgen counts validation messages with.
fn messenger_info(
    counter: &Arc<ValidationCounter>,
) -> vk::DebugUtilsMessengerCreateInfoEXT<'static> {
    vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(
            vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
        )
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
        )
        .pfn_user_callback(Some(debug_callback))
        .user_data(Arc::as_ptr(counter) as *mut c_void)
}

impl Instance {
    /// Loads Vulkan and creates an instance; with `validation` the Khronos layer must be installed.
    pub fn new(validation: bool) -> Result<Instance> {
        // SAFETY: loading the system Vulkan loader; failure is reported, not assumed.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| {
            Error::NoDevice(format!(
                "cannot load the Vulkan loader (libvulkan.so.1): {e}"
            ))
        })?;
        // SAFETY: plain enumeration calls on a valid entry.
        let layers = unsafe { entry.enumerate_instance_layer_properties() }
            .vk("vkEnumerateInstanceLayerProperties")?;
        // SAFETY: as above.
        let exts = unsafe { entry.enumerate_instance_extension_properties(None) }
            .vk("vkEnumerateInstanceExtensionProperties")?;
        let has_layer = layers
            .iter()
            .any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER));
        if validation && !has_layer {
            return Err(Error::NoDevice(
                "STDGEN_VALIDATION=1 but VK_LAYER_KHRONOS_validation is not installed (Debian: vulkan-validationlayers)"
                    .into(),
            ));
        }
        let has_debug_utils = exts.iter().any(|e| {
            e.extension_name_as_c_str()
                .is_ok_and(|n| n == ash::ext::debug_utils::NAME)
        });

        let app = vk::ApplicationInfo::default()
            .application_name(c"stdgen")
            .engine_name(c"stdgen")
            .api_version(vk::API_VERSION_1_2);
        let layer_names: Vec<*const i8> = if validation {
            vec![VALIDATION_LAYER.as_ptr()]
        } else {
            vec![]
        };
        let ext_names: Vec<*const i8> = if has_debug_utils {
            vec![ash::ext::debug_utils::NAME.as_ptr()]
        } else {
            vec![]
        };

        let validation_counter = Arc::new(ValidationCounter::default());
        let mut messenger_info = messenger_info(&validation_counter);
        let mut info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layer_names)
            .enabled_extension_names(&ext_names);
        if validation && has_debug_utils {
            // Chained so that messages from instance creation itself are counted too.
            info = info.push_next(&mut messenger_info);
        }
        // SAFETY: all pointers in `info` outlive the call.
        let raw = unsafe { entry.create_instance(&info, None) }.vk("vkCreateInstance")?;
        let debug_utils =
            has_debug_utils.then(|| ash::ext::debug_utils::Instance::new(&entry, &raw));
        let mut messenger = vk::DebugUtilsMessengerEXT::null();
        if validation {
            if let Some(du) = &debug_utils {
                // SAFETY: valid instance; the counter outlives the messenger (both owned by `Instance`).
                messenger = match unsafe { du.create_debug_utils_messenger(&messenger_info, None) }
                {
                    Ok(m) => m,
                    Err(e) => {
                        // SAFETY: nothing else was created from this instance yet.
                        unsafe { raw.destroy_instance(None) };
                        return Err(conv::map_err("vkCreateDebugUtilsMessengerEXT", e));
                    }
                };
            }
        }
        Ok(Instance {
            _entry: entry,
            raw,
            debug_utils,
            messenger,
            validation: validation_counter,
            validation_enabled: validation,
            owned: true,
        })
    }

    /// Wraps an engine's instance, loading its functions through `get_instance_proc_addr` (the loader's
    /// when `None`). With `debug_utils` (the engine enabled `VK_EXT_debug_utils`) stdgen names its objects
    /// and, with `validation`, registers its counting messenger on the instance (destroyed with the
    /// context; it counts every message of the instance, the engine's own included). Without
    /// `debug_utils` nothing can be counted: the engine's own messenger sees stdgen's messages.
    ///
    /// # Safety
    /// `raw` is a live instance that outlives the returned value, created with `VK_EXT_debug_utils` when
    /// `debug_utils` is set; `get_instance_proc_addr` is that instance's loader entry point.
    pub(crate) unsafe fn external(
        raw: vk::Instance,
        get_instance_proc_addr: Option<vk::PFN_vkGetInstanceProcAddr>,
        debug_utils: bool,
        validation: bool,
    ) -> Result<Instance> {
        let entry = match get_instance_proc_addr {
            // SAFETY: the engine's entry point, per the caller.
            Some(f) => unsafe {
                ash::Entry::from_static_fn(ash::StaticFn {
                    get_instance_proc_addr: f,
                })
            },
            // SAFETY: loading the system Vulkan loader; failure is reported, not assumed.
            None => unsafe { ash::Entry::load() }.map_err(|e| {
                Error::NoDevice(format!(
                    "vulkan_device.get_instance_proc_addr is NULL and the Vulkan loader (libvulkan.so.1) cannot be loaded: {e}"
                ))
            })?,
        };
        // SAFETY: `raw` is live and belongs to this entry point (per the caller).
        let instance = unsafe { ash::Instance::load(entry.static_fn(), raw) };
        let debug_utils =
            debug_utils.then(|| ash::ext::debug_utils::Instance::new(&entry, &instance));
        let counter = Arc::new(ValidationCounter::default());
        let mut messenger = vk::DebugUtilsMessengerEXT::null();
        if validation {
            if let Some(du) = &debug_utils {
                // SAFETY: valid instance with the extension enabled (per the caller); the counter outlives
                // the messenger (both owned by the returned value).
                messenger =
                    unsafe { du.create_debug_utils_messenger(&messenger_info(&counter), None) }
                        .vk("vkCreateDebugUtilsMessengerEXT (on the engine's instance)")?;
            }
        }
        Ok(Instance {
            _entry: entry,
            raw: instance,
            validation_enabled: validation && debug_utils.is_some(),
            debug_utils,
            messenger,
            validation: counter,
            owned: false,
        })
    }

    /// Physical devices with their properties, in the loader's order.
    pub fn physical_devices(&self) -> Result<Vec<(vk::PhysicalDevice, DeviceInfo)>> {
        // SAFETY: valid instance.
        let pds =
            unsafe { self.raw.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
        let mut out = Vec::new();
        for (index, pd) in pds.into_iter().enumerate() {
            out.push((pd, self.describe(index as u32, pd)));
        }
        Ok(out)
    }

    pub(crate) fn describe(&self, index: u32, pd: vk::PhysicalDevice) -> DeviceInfo {
        // SAFETY: `pd` comes from this instance.
        let props = unsafe { self.raw.get_physical_device_properties(pd) };
        // SAFETY: as above.
        let mem = unsafe { self.raw.get_physical_device_memory_properties(pd) };
        // SAFETY: as above.
        let queues = unsafe { self.raw.get_physical_device_queue_family_properties(pd) };
        let l = &props.limits;
        let device_local: u64 = mem.memory_heaps[..mem.memory_heap_count as usize]
            .iter()
            .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
            .map(|h| h.size)
            .sum();
        let mut sub = vk::PhysicalDeviceSubgroupProperties::default();
        let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut sub);
        // SAFETY: Vulkan 1.1 query on a valid device; the chained struct outlives the call.
        unsafe { self.raw.get_physical_device_properties2(pd, &mut p2) };
        DeviceInfo {
            index,
            name: props
                .device_name_as_c_str()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            device_type: conv::device_type_name(props.device_type),
            type_rank: conv::device_type_rank(props.device_type),
            api_version: conv::version_string(props.api_version),
            driver_version: props.driver_version,
            vendor_id: props.vendor_id,
            device_id: props.device_id,
            has_compute: queues
                .iter()
                .any(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE)),
            api_ok: props.api_version >= vk::API_VERSION_1_1,
            limits: DeviceLimits {
                max_storage_buffer_range: l.max_storage_buffer_range as u64,
                max_memory_allocation_size: 0,
                max_compute_shared_memory_size: l.max_compute_shared_memory_size,
                max_compute_work_group_count: l.max_compute_work_group_count,
                max_compute_work_group_invocations: l.max_compute_work_group_invocations,
                max_push_constants_size: l.max_push_constants_size,
                min_storage_buffer_offset_alignment: l.min_storage_buffer_offset_alignment,
                timestamp_period_ns: l.timestamp_period,
                subgroup_size: sub.subgroup_size,
                subgroup_broadcast: sub.supported_stages.contains(vk::ShaderStageFlags::COMPUTE)
                    && sub.supported_operations.contains(
                        vk::SubgroupFeatureFlags::BASIC | vk::SubgroupFeatureFlags::BALLOT,
                    ),
                device_local_bytes: device_local,
            },
        }
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        if let Some(du) = &self.debug_utils {
            if self.messenger != vk::DebugUtilsMessengerEXT::null() {
                // SAFETY: the messenger was created by this instance; no device outlives `self`.
                unsafe { du.destroy_debug_utils_messenger(self.messenger, None) };
            }
        }
        if self.owned {
            // SAFETY: every object derived from the instance (devices, messenger) is gone.
            unsafe { self.raw.destroy_instance(None) };
        }
    }
}

/// The limits stdgen plans its work with.
#[derive(Debug, Clone, Default)]
pub struct DeviceLimits {
    /// Largest range of one storage-buffer binding (bytes).
    pub max_storage_buffer_range: u64,
    /// Largest single allocation (bytes), from Vulkan 1.1 maintenance3 (0 = not reported).
    pub max_memory_allocation_size: u64,
    /// Workgroup shared memory (bytes).
    pub max_compute_shared_memory_size: u32,
    /// Workgroups per dispatch dimension.
    pub max_compute_work_group_count: [u32; 3],
    /// Invocations per workgroup.
    pub max_compute_work_group_invocations: u32,
    /// Push-constant bytes.
    pub max_push_constants_size: u32,
    /// Alignment of storage-buffer binding offsets.
    pub min_storage_buffer_offset_alignment: u64,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    /// Subgroup size of compute shaders.
    pub subgroup_size: u32,
    /// Whether compute shaders may use basic and ballot subgroup operations (`subgroupBroadcast`).
    pub subgroup_broadcast: bool,
    /// Total size of the device-local heaps (bytes).
    pub device_local_bytes: u64,
}

/// A Vulkan device as `stdgen devices` lists it.
#[derive(Debug, Clone)]
pub struct DeviceInfo {
    /// Index in the loader's enumeration order (what `STDGEN_DEVICE=<index>` and `--device` take).
    pub index: u32,
    /// Driver-reported name.
    pub name: String,
    /// "discrete", "integrated", "virtual", "cpu" or "other".
    pub device_type: &'static str,
    pub(crate) type_rank: u32,
    /// Supported Vulkan version.
    pub api_version: String,
    /// Driver version (vendor-specific encoding).
    pub driver_version: u32,
    /// PCI vendor id.
    pub vendor_id: u32,
    /// PCI device id.
    pub device_id: u32,
    /// Whether a queue family supports compute.
    pub has_compute: bool,
    /// Whether the device supports Vulkan 1.1 (required).
    pub api_ok: bool,
    /// Limits that shape how work is split.
    pub limits: DeviceLimits,
}

impl DeviceInfo {
    /// Whether stdgen can run on this device.
    pub fn usable(&self) -> bool {
        self.has_compute && self.api_ok
    }
}

/// Which device to use.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum DeviceChoice {
    /// The best usable device: discrete > integrated > virtual > CPU (or `STDGEN_DEVICE`).
    #[default]
    Auto,
    /// The device with this enumeration index.
    Index(u32),
    /// The first device whose name contains this substring (case-insensitive).
    Name(String),
}

impl DeviceChoice {
    /// Parses `STDGEN_DEVICE`-style text: a number is an index, anything else a name substring.
    pub fn parse(s: &str) -> DeviceChoice {
        match s.trim().parse::<u32>() {
            Ok(i) => DeviceChoice::Index(i),
            Err(_) => DeviceChoice::Name(s.trim().to_string()),
        }
    }

    /// The choice from `STDGEN_DEVICE`, or `Auto`.
    pub fn from_env() -> DeviceChoice {
        match std::env::var("STDGEN_DEVICE") {
            Ok(s) if !s.trim().is_empty() => DeviceChoice::parse(&s),
            _ => DeviceChoice::Auto,
        }
    }

    /// Picks a device from `list`; errors name the choice and list what exists.
    pub fn select(&self, list: &[DeviceInfo]) -> Result<usize> {
        let names = || {
            list.iter()
                .map(|d| format!("{}: {}", d.index, d.name))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let found = match self {
            DeviceChoice::Auto => list
                .iter()
                .enumerate()
                .filter(|(_, d)| d.usable())
                .min_by_key(|(_, d)| (d.type_rank, d.index))
                .map(|(i, _)| i),
            DeviceChoice::Index(ix) => list.iter().position(|d| d.index == *ix),
            DeviceChoice::Name(n) => {
                let n = n.to_lowercase();
                list.iter().position(|d| d.name.to_lowercase().contains(&n))
            }
        };
        match found {
            Some(i) if list[i].usable() => Ok(i),
            Some(i) => Err(Error::NoDevice(format!(
                "device {} ({}) has no compute queue or lacks Vulkan 1.1",
                list[i].index, list[i].name
            ))),
            None if list.is_empty() => Err(Error::NoDevice(
                "no Vulkan device found (on Debian: apt install mesa-vulkan-drivers for the lavapipe CPU driver)".into(),
            )),
            None => Err(Error::NoDevice(format!("no device matches {self:?}; devices: {}", names()))),
        }
    }
}
