//! The logical device, its queue, the allocator and the pipeline cache: everything a [`Gpu`] shares.

use super::conv::VkResultExt;
use super::debug::DebugNames;
use super::instance::{DeviceChoice, DeviceInfo, Instance, ValidationCounter};
use super::pipeline::{KernelDef, Pipeline};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use parking_lot::Mutex;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// How to open a [`Gpu`].
#[derive(Debug, Clone, Default)]
pub struct GpuOptions {
    /// Which device; `Auto` honours `STDGEN_DEVICE`.
    pub device: DeviceChoice,
    /// Enable the Khronos validation layer; `None` reads `STDGEN_VALIDATION=1`.
    pub validation: Option<bool>,
}

/// Device-memory accounting: what is allocated now, the peak, and an optional budget.
#[derive(Debug, Default)]
pub struct MemoryStats {
    pub(crate) current: AtomicU64,
    pub(crate) peak: AtomicU64,
}

impl MemoryStats {
    /// Bytes of buffers alive now.
    pub fn current(&self) -> u64 {
        self.current.load(Ordering::Relaxed)
    }

    /// Highest `current` seen since the last [`MemoryStats::reset_peak`].
    pub fn peak(&self) -> u64 {
        self.peak.load(Ordering::Relaxed)
    }

    /// Restarts peak tracking from the current level.
    pub fn reset_peak(&self) {
        self.peak.store(self.current(), Ordering::Relaxed);
    }

    pub(crate) fn add(&self, bytes: u64) {
        let now = self.current.fetch_add(bytes, Ordering::Relaxed) + bytes;
        self.peak.fetch_max(now, Ordering::Relaxed);
    }

    pub(crate) fn sub(&self, bytes: u64) {
        self.current.fetch_sub(bytes, Ordering::Relaxed);
    }
}

/// The engine's queue-lock callbacks (`lock(user)` before, `unlock(user)` after every use of the queue that
/// Vulkan requires to be externally synchronised), for a device stdgen shares with an engine.
#[derive(Clone, Copy)]
pub struct QueueLock {
    /// Called before the queue is used.
    pub lock: unsafe extern "C" fn(user: *mut std::ffi::c_void),
    /// Called after the queue was used, once per `lock`.
    pub unlock: unsafe extern "C" fn(user: *mut std::ffi::c_void),
    /// Passed to both.
    pub user: *mut std::ffi::c_void,
}

// SAFETY: the engine promises (C ABI docs) that its callbacks may be called from any thread with `user`.
unsafe impl Send for QueueLock {}
// SAFETY: as above.
unsafe impl Sync for QueueLock {}

impl std::fmt::Debug for QueueLock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "QueueLock({:p})", self.user)
    }
}

/// State shared by every object made from one device.
pub struct DeviceShared {
    pub(crate) raw: ash::Device,
    pub(crate) physical: vk::PhysicalDevice,
    pub(crate) queue: Mutex<vk::Queue>,
    pub(crate) queue_family: u32,
    pub(crate) timestamps: bool,
    pub(crate) allocator: Mutex<Option<Allocator>>,
    pub(crate) pipelines: Mutex<HashMap<&'static str, Arc<Pipeline>>>,
    pub(crate) names: DebugNames,
    pub(crate) info: DeviceInfo,
    pub(crate) memory: MemoryStats,
    /// The engine's queue lock, for a device stdgen does not own.
    pub(crate) queue_lock: Option<QueueLock>,
    /// Whether stdgen created the device (and destroys it); false for an engine's device.
    pub(crate) owns_device: bool,
    // Dropped last: the device must go before the instance.
    pub(crate) instance: Instance,
}

impl DeviceShared {
    /// Gives a Vulkan object a debug name (no-op without VK_EXT_debug_utils).
    pub(crate) fn set_name<H: vk::Handle>(&self, handle: H, name: &str) {
        self.names.set(handle, name);
    }

    /// Runs `f` with the queue, holding stdgen's queue mutex and, on an engine's device, the engine's
    /// queue lock (lock before, unlock after, also when `f` fails).
    pub(crate) fn with_queue<T>(&self, f: impl FnOnce(vk::Queue) -> T) -> T {
        let queue = self.queue.lock();
        struct Unlock(Option<QueueLock>);
        impl Drop for Unlock {
            fn drop(&mut self) {
                if let Some(l) = self.0 {
                    // SAFETY: the engine's callback, called once per `lock` with its own user pointer.
                    unsafe { (l.unlock)(l.user) };
                }
            }
        }
        if let Some(l) = self.queue_lock {
            // SAFETY: as above.
            unsafe { (l.lock)(l.user) };
        }
        let _unlock = Unlock(self.queue_lock);
        f(*queue)
    }
}

impl Drop for DeviceShared {
    fn drop(&mut self) {
        // Every object holding an `Arc<DeviceShared>` (buffers, recorders) is gone, so nothing but the
        // pipelines and the allocator uses the device any more.
        if self.owns_device {
            // SAFETY: a valid device; waiting is always allowed (stdgen's own device has only its queue).
            let _ = unsafe { self.raw.device_wait_idle() };
        }
        // On an engine's device no wait is needed (nor allowed without every queue's lock): every stdgen
        // submission waits for its fence before returning, so none is in flight here.
        for (_, p) in self.pipelines.lock().drain() {
            // SAFETY: the device is idle, so no submission uses the pipeline.
            unsafe { p.destroy(&self.raw) };
        }
        // The allocator frees its memory blocks when dropped; it must go before the device.
        drop(self.allocator.lock().take());
        if self.owns_device {
            // SAFETY: every child object (pipelines, buffers, memory) was destroyed above or by its owner.
            unsafe { self.raw.destroy_device(None) };
        }
    }
}

/// What [`Gpu::assemble`] builds a [`Gpu`] from.
pub(crate) struct Parts {
    pub(crate) instance: Instance,
    pub(crate) physical: vk::PhysicalDevice,
    pub(crate) raw: ash::Device,
    pub(crate) queue: vk::Queue,
    pub(crate) family: u32,
    pub(crate) timestamps: bool,
    pub(crate) info: DeviceInfo,
    pub(crate) queue_lock: Option<QueueLock>,
    pub(crate) owns_device: bool,
}

/// An open Vulkan device: cheap to clone, shareable between threads.
#[derive(Clone)]
pub struct Gpu {
    pub(crate) shared: Arc<DeviceShared>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Gpu({} [{}])",
            self.shared.info.name, self.shared.info.device_type
        )
    }
}

fn env_flag(name: &str) -> bool {
    std::env::var(name).is_ok_and(|v| v == "1" || v.eq_ignore_ascii_case("true"))
}

impl Gpu {
    /// Lists the Vulkan devices of this machine.
    pub fn devices() -> Result<Vec<DeviceInfo>> {
        let instance = Instance::new(false)?;
        Ok(instance
            .physical_devices()?
            .into_iter()
            .map(|(_, i)| i)
            .collect())
    }

    /// Opens a device. `STDGEN_MAX_BINDING_BYTES=N` caps the storage-binding range at `N` bytes (see
    /// [`Gpu::new_with_binding_cap`]).
    pub fn new(opts: &GpuOptions) -> Result<Gpu> {
        let cap =
            match std::env::var("STDGEN_MAX_BINDING_BYTES") {
                Ok(v) => Some(v.trim().parse::<u64>().ok().filter(|&n| n > 0).ok_or_else(
                    || {
                        Error::invalid(format!(
                            "STDGEN_MAX_BINDING_BYTES={v:?} is not a positive number of bytes"
                        ))
                    },
                )?),
                Err(_) => None,
            };
        Gpu::new_with_binding_cap(opts, cap)
    }

    /// Opens a device whose storage bindings cover at most `cap` bytes (when smaller than the device's
    /// own `maxStorageBufferRange`): emulates an integrated or mobile GPU's binding limit, and lets tests force
    /// the extraction to split its lattice on small cases. `None` leaves the device's limit.
    pub fn new_with_binding_cap(opts: &GpuOptions, cap: Option<u64>) -> Result<Gpu> {
        let validation = opts
            .validation
            .unwrap_or_else(|| env_flag("STDGEN_VALIDATION"));
        let instance = Instance::new(validation)?;
        let list = instance.physical_devices()?;
        let infos: Vec<DeviceInfo> = list.iter().map(|(_, i)| i.clone()).collect();
        let choice = if opts.device == DeviceChoice::Auto {
            DeviceChoice::from_env()
        } else {
            opts.device.clone()
        };
        let picked = choice.select(&infos)?;
        let (physical, mut info) = list[picked].clone();

        // SAFETY: `physical` belongs to `instance`.
        let families = unsafe {
            instance
                .raw
                .get_physical_device_queue_family_properties(physical)
        };
        // Prefer a compute-only family (async compute on discrete GPUs), else any compute family.
        let family = families
            .iter()
            .position(|q| {
                q.queue_flags.contains(vk::QueueFlags::COMPUTE)
                    && !q.queue_flags.contains(vk::QueueFlags::GRAPHICS)
            })
            .or_else(|| {
                families
                    .iter()
                    .position(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE))
            })
            .ok_or_else(|| Error::NoDevice(format!("device {} has no compute queue", info.name)))?;
        let timestamps =
            families[family].timestamp_valid_bits > 0 && info.limits.timestamp_period_ns > 0.0;

        let mut maint3 = vk::PhysicalDeviceMaintenance3Properties::default();
        let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut maint3);
        // SAFETY: Vulkan 1.1 query; chained struct outlives the call.
        unsafe {
            instance
                .raw
                .get_physical_device_properties2(physical, &mut p2)
        };
        info.limits.max_memory_allocation_size = maint3.max_memory_allocation_size;
        if let Some(cap) = cap {
            if cap == 0 {
                return Err(Error::invalid("storage-binding cap of 0 bytes"));
            }
            info.limits.max_storage_buffer_range = info.limits.max_storage_buffer_range.min(cap);
        }

        let priorities = [1.0f32];
        let queue_info = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family as u32)
            .queue_priorities(&priorities)];
        let features = vk::PhysicalDeviceFeatures::default();
        let device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_info)
            .enabled_features(&features);
        // SAFETY: valid physical device and create info.
        let raw = unsafe { instance.raw.create_device(physical, &device_info, None) }
            .vk("vkCreateDevice")?;
        // SAFETY: family/queue index 0 were requested above.
        let queue = unsafe { raw.get_device_queue(family as u32, 0) };

        Gpu::assemble(Parts {
            instance,
            physical,
            raw,
            queue,
            family: family as u32,
            timestamps,
            info,
            queue_lock: None,
            owns_device: true,
        })
    }

    /// Finishes opening a device (own or an engine's): the allocator, debug names and the shared state. On
    /// failure stdgen's own device is destroyed; an engine's is left alone.
    pub(crate) fn assemble(p: Parts) -> Result<Gpu> {
        let Parts {
            instance,
            physical,
            raw,
            queue,
            family,
            timestamps,
            info,
            queue_lock,
            owns_device,
        } = p;
        let validation = instance.validation_enabled;
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.raw.clone(),
            device: raw.clone(),
            physical_device: physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(e) => {
                if owns_device {
                    // SAFETY: nothing was created from the device yet.
                    unsafe { raw.destroy_device(None) };
                }
                return Err(Error::Vulkan(format!("gpu-allocator: {e}")));
            }
        };
        let names = DebugNames::new(&instance.raw, instance.debug_utils.as_ref(), &raw);
        let shared = DeviceShared {
            raw,
            physical,
            queue: Mutex::new(queue),
            queue_family: family,
            timestamps,
            allocator: Mutex::new(Some(allocator)),
            pipelines: Mutex::new(HashMap::new()),
            names,
            info,
            memory: MemoryStats::default(),
            queue_lock,
            owns_device,
            instance,
        };
        if owns_device {
            shared.set_name(shared.raw.handle(), "stdgen device");
            shared.set_name(queue, "stdgen compute queue");
        }
        crate::log!(
            Info,
            "using device {} '{}' ({}, Vulkan {}){}{}",
            shared.info.index,
            shared.info.name,
            shared.info.device_type,
            shared.info.api_version,
            if owns_device { "" } else { ", the engine's" },
            if validation { " with validation" } else { "" }
        );
        Ok(Gpu {
            shared: Arc::new(shared),
        })
    }

    /// The device's description and limits.
    pub fn info(&self) -> &DeviceInfo {
        &self.shared.info
    }

    /// Device-memory accounting of buffers made by this device.
    pub fn memory(&self) -> &MemoryStats {
        &self.shared.memory
    }

    /// Whether stdgen created this device (false for an engine's device from [`Gpu::from_external`]).
    pub fn owns_device(&self) -> bool {
        self.shared.owns_device
    }

    /// Whether the validation layer is on.
    pub fn validation_enabled(&self) -> bool {
        self.shared.instance.validation_enabled
    }

    /// The validation-message counter; keep a clone to read it after the device is gone (leak reports).
    pub fn validation_counter(&self) -> Arc<ValidationCounter> {
        self.shared.instance.validation.clone()
    }

    /// Validation messages (warnings + errors) seen so far.
    pub fn validation_messages(&self) -> u64 {
        self.shared.instance.validation.count()
    }

    /// Fails if the validation layer reported anything, naming the count (the messages went to the log).
    pub fn check_validation(&self) -> Result<()> {
        match self.validation_messages() {
            0 => Ok(()),
            n => Err(Error::internal(format!(
                "the Vulkan validation layer reported {n} message(s)"
            ))),
        }
    }

    /// Largest byte range one storage binding may cover, respecting the device's limit.
    pub fn max_binding_bytes(&self) -> u64 {
        let l = &self.shared.info.limits;
        let mut m = l.max_storage_buffer_range;
        if l.max_memory_allocation_size > 0 {
            m = m.min(l.max_memory_allocation_size);
        }
        m
    }
}

impl Gpu {
    /// The pipeline of `def`, created on first use and cached for the device's lifetime.
    pub fn pipeline(&self, def: &KernelDef) -> Result<Arc<Pipeline>> {
        if let Some(p) = self.shared.pipelines.lock().get(def.name) {
            return Ok(p.clone());
        }
        let shared = &self.shared;
        let p = Arc::new(Pipeline::create(
            &shared.raw,
            &shared.names,
            &shared.info.limits,
            def,
        )?);
        let mut cache = shared.pipelines.lock();
        // Another thread may have raced us; keep the first and destroy ours.
        if let Some(existing) = cache.get(def.name) {
            // SAFETY: our pipeline was never used by a submission.
            unsafe { p.destroy(&shared.raw) };
            return Ok(existing.clone());
        }
        cache.insert(def.name, p.clone());
        Ok(p)
    }
}
