//! An engine's Vulkan device: [`Gpu::from_external`] checks that stdgen can run on it and opens a [`Gpu`]
//! on it without owning it (stdgen never destroys the engine's instance or device, and destroys what it
//! created on them when the last `Gpu` clone goes).
//!
//! What stdgen needs of a device, and so checks: Vulkan 1.1 on the instance (as the engine created it) and
//! the device (`vkGetPhysicalDeviceProperties2`, SPIR-V 1.3); a queue family with compute and the queue
//! index in it; subgroup operations in compute shaders (basic, arithmetic and ballot: the kernels'
//! `subgroupAdd`/`subgroupMin`/`subgroupMax` and `subgroupBroadcast`). stdgen's own device ([`Gpu::new`])
//! enables no device feature and no device extension, so an engine's device needs none either.

use super::conv;
use super::device::{Gpu, Parts, QueueLock};
use super::instance::Instance;
use crate::{Error, Result};
use ash::vk;

/// An engine's Vulkan objects, as raw handles.
#[derive(Debug, Clone, Copy)]
pub struct ExternalDevice {
    /// The engine's instance.
    pub instance: vk::Instance,
    /// The physical device `device` was created from.
    pub physical_device: vk::PhysicalDevice,
    /// The engine's device.
    pub device: vk::Device,
    /// A queue family of `device` with compute.
    pub queue_family_index: u32,
    /// A queue of that family the engine created.
    pub queue_index: u32,
    /// The instance's `vkGetInstanceProcAddr` (`None`: the system loader's).
    pub get_instance_proc_addr: Option<vk::PFN_vkGetInstanceProcAddr>,
    /// `VkApplicationInfo::apiVersion` the engine created the instance with (0 means 1.0, as in Vulkan).
    pub api_version: u32,
    /// Whether the engine enabled `VK_EXT_debug_utils` on the instance (stdgen then names its objects and,
    /// with validation, counts messages with a messenger of its own on the instance).
    pub debug_utils: bool,
    /// The engine's queue lock, held around every `vkQueueSubmit` stdgen makes on the queue.
    pub queue_lock: Option<QueueLock>,
}

/// What [`check_device`] judges, as the device reports it.
#[derive(Debug, Clone)]
pub struct DeviceFacts {
    /// The instance's API version as the engine created it.
    pub instance_api: u32,
    /// The device's supported API version.
    pub device_api: u32,
    /// Flags and queue counts of the device's queue families.
    pub families: Vec<(vk::QueueFlags, u32)>,
    /// Compute-shader subgroup support.
    pub subgroup_stages: vk::ShaderStageFlags,
    /// Supported subgroup operations.
    pub subgroup_ops: vk::SubgroupFeatureFlags,
}

/// The subgroup operations stdgen's kernels use (from the SPIR-V capabilities build.rs emits:
/// GroupNonUniform, GroupNonUniformArithmetic, GroupNonUniformBallot).
pub const REQUIRED_SUBGROUP_OPS: vk::SubgroupFeatureFlags = vk::SubgroupFeatureFlags::from_raw(
    vk::SubgroupFeatureFlags::BASIC.as_raw()
        | vk::SubgroupFeatureFlags::ARITHMETIC.as_raw()
        | vk::SubgroupFeatureFlags::BALLOT.as_raw(),
);

/// Refuses a device stdgen cannot run on, naming the first unmet requirement and the value found.
pub fn check_device(f: &DeviceFacts, family: u32, queue_index: u32) -> Result<()> {
    // Vulkan: an apiVersion of 0 means 1.0.
    let instance_api = if f.instance_api == 0 {
        vk::API_VERSION_1_0
    } else {
        f.instance_api
    };
    if instance_api < vk::API_VERSION_1_1 {
        return Err(Error::NoDevice(format!(
            "vulkan->api_version {} is below Vulkan 1.1, which stdgen needs (vkGetPhysicalDeviceProperties2, SPIR-V 1.3 subgroup operations): create the instance with VK_API_VERSION_1_1 or later",
            conv::version_string(instance_api)
        )));
    }
    if f.device_api < vk::API_VERSION_1_1 {
        return Err(Error::NoDevice(format!(
            "the physical device supports Vulkan {}, below the 1.1 stdgen needs",
            conv::version_string(f.device_api)
        )));
    }
    let Some(&(flags, count)) = f.families.get(family as usize) else {
        return Err(Error::invalid(format!(
            "vulkan->queue_family_index {family} is out of range (the device has {} queue families)",
            f.families.len()
        )));
    };
    if !flags.contains(vk::QueueFlags::COMPUTE) {
        let with: Vec<String> = f
            .families
            .iter()
            .enumerate()
            .filter(|(_, q)| q.0.contains(vk::QueueFlags::COMPUTE))
            .map(|(i, _)| i.to_string())
            .collect();
        return Err(Error::NoDevice(format!(
            "vulkan->queue_family_index {family} has no VK_QUEUE_COMPUTE_BIT (flags {flags:?}); families with compute: [{}]",
            with.join(", ")
        )));
    }
    if queue_index >= count {
        return Err(Error::invalid(format!(
            "vulkan->queue_index {queue_index} is out of range (queue family {family} has {count} queues)"
        )));
    }
    if !f.subgroup_stages.contains(vk::ShaderStageFlags::COMPUTE) {
        return Err(Error::NoDevice(format!(
            "the device has no subgroup operations in compute shaders (subgroupSupportedStages {:?}), which stdgen's kernels use",
            f.subgroup_stages
        )));
    }
    if !f.subgroup_ops.contains(REQUIRED_SUBGROUP_OPS) {
        return Err(Error::NoDevice(format!(
            "the device lacks subgroup operations stdgen's kernels use: supported {:?}, needed {:?}",
            f.subgroup_ops, REQUIRED_SUBGROUP_OPS
        )));
    }
    Ok(())
}

impl Gpu {
    /// Opens a [`Gpu`] on an engine's device after checking it ([`check_device`]). `validation` (`None`:
    /// `STDGEN_VALIDATION=1`) registers stdgen's counting messenger when the engine enabled
    /// `VK_EXT_debug_utils` ([`ExternalDevice::debug_utils`]); otherwise nothing is counted.
    ///
    /// # Safety
    /// The handles are live, belong together (the device was created from the physical device of the
    /// instance with the queue `queue_index` of `queue_family_index`), and outlive every clone of the
    /// returned `Gpu` and everything made from it; `get_instance_proc_addr` belongs to the instance.
    pub unsafe fn from_external(ext: &ExternalDevice, validation: Option<bool>) -> Result<Gpu> {
        if ext.instance == vk::Instance::null() {
            return Err(Error::invalid("vulkan->instance is NULL"));
        }
        if ext.physical_device == vk::PhysicalDevice::null() {
            return Err(Error::invalid("vulkan->physical_device is NULL"));
        }
        if ext.device == vk::Device::null() {
            return Err(Error::invalid("vulkan->device is NULL"));
        }
        let validation = validation.unwrap_or_else(|| {
            std::env::var("STDGEN_VALIDATION")
                .is_ok_and(|v| v == "1" || v.eq_ignore_ascii_case("true"))
        });
        // SAFETY: per this function's contract.
        let instance = unsafe {
            Instance::external(
                ext.instance,
                ext.get_instance_proc_addr,
                ext.debug_utils,
                validation,
            )
        }?;
        let pd = ext.physical_device;
        // SAFETY: `pd` belongs to the instance (per the contract); a Vulkan 1.0 query.
        let props = unsafe { instance.raw.get_physical_device_properties(pd) };
        // SAFETY: as above.
        let families = unsafe { instance.raw.get_physical_device_queue_family_properties(pd) };
        let mut facts = DeviceFacts {
            instance_api: ext.api_version,
            device_api: props.api_version,
            families: families
                .iter()
                .map(|q| (q.queue_flags, q.queue_count))
                .collect(),
            subgroup_stages: vk::ShaderStageFlags::empty(),
            subgroup_ops: vk::SubgroupFeatureFlags::empty(),
        };
        // The version checks come first: the queries below need Vulkan 1.1.
        let mut v11 = facts.clone();
        v11.subgroup_stages = vk::ShaderStageFlags::COMPUTE;
        v11.subgroup_ops = REQUIRED_SUBGROUP_OPS;
        check_device(&v11, ext.queue_family_index, ext.queue_index)?;
        let mut sub = vk::PhysicalDeviceSubgroupProperties::default();
        let mut maint3 = vk::PhysicalDeviceMaintenance3Properties::default();
        let mut p2 = vk::PhysicalDeviceProperties2::default()
            .push_next(&mut sub)
            .push_next(&mut maint3);
        // SAFETY: a Vulkan 1.1 query (the versions were checked); the chained structs outlive the call.
        unsafe { instance.raw.get_physical_device_properties2(pd, &mut p2) };
        facts.subgroup_stages = sub.supported_stages;
        facts.subgroup_ops = sub.supported_operations;
        check_device(&facts, ext.queue_family_index, ext.queue_index)?;

        // The physical device's index in the instance's list, for `info()` (u32::MAX if not found).
        // SAFETY: valid instance.
        let index = unsafe { instance.raw.enumerate_physical_devices() }
            .ok()
            .and_then(|l| l.iter().position(|&p| p == pd))
            .map_or(u32::MAX, |i| i as u32);
        let mut info = instance.describe(index, pd);
        info.limits.max_memory_allocation_size = maint3.max_memory_allocation_size;
        let family = ext.queue_family_index;
        let timestamps = families[family as usize].timestamp_valid_bits > 0
            && info.limits.timestamp_period_ns > 0.0;
        // SAFETY: the device is live and was created from `pd` of this instance (per the contract).
        let raw = unsafe { ash::Device::load(instance.raw.fp_v1_0(), ext.device) };
        // SAFETY: the engine created this queue (per the contract; the index was checked against the
        // family's queue count).
        let queue = unsafe { raw.get_device_queue(family, ext.queue_index) };
        Gpu::assemble(Parts {
            instance,
            physical: pd,
            raw,
            queue,
            family,
            timestamps,
            info,
            queue_lock: ext.queue_lock,
            owns_device: false,
        })
    }
}
