//! stdgen on the engine's own Vulkan device, through the C ABI (lavapipe). The test plays the engine: it
//! creates its instance (Khronos validation layer and VK_EXT_debug_utils on, its own messenger counting
//! every warning and error: a message fails the test) and device (one queue of a compute family) with ash,
//! and passes them to `stdgen_context_create_vulkan`:
//! - with the queue-lock callbacks and its own vkGetInstanceProcAddr: a reference character is generated,
//!   layer 0 handed out as a VkBuffer and its two textures as VkImages; the test reads them back through
//!   its own command buffer into host-visible memory and compares every byte with `stdgen_result_layer`
//!   and `stdgen_result_texture` (exact: the same data copied); the formats follow the colour space
//!   (SRGB / UNORM), the layout is SHADER_READ_ONLY_OPTIMAL; the lock was called, balanced and never nested;
//! - without callbacks and with a NULL vkGetInstanceProcAddr (the loader's): one more hand-out, compared;
//! - refusals, each with its status and a message naming the value: queue family and queue index out of
//!   range, an instance API version of 1.0, one queue callback without the other, NULL handles, unknown
//!   flags, a too-small `struct_size`, a device index together with an engine device; a context on
//!   stdgen's own device refuses hand-outs by name;
//! - after every context is gone the engine's device still works (the test fills and reads a buffer),
//!   and the validation layer said nothing throughout, including at the device's destruction (so stdgen
//!   destroyed everything it made on it, and the test everything it was handed).
//!
//! What a device lacks that stdgen needs (no compute in a family, Vulkan below 1.1, subgroup arithmetic)
//! cannot be made on lavapipe: tests/gpu_external.rs checks those refusals on device descriptions.

mod support;

use ash::vk::{self, Handle};
use std::ffi::{c_void, CStr};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use stdgen::ffi::*;
use support::ffi::message;

static MESSAGES: AtomicU64 = AtomicU64::new(0);

unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    if severity.intersects(
        vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
            | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
    ) {
        MESSAGES.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the layer passes a valid struct with a NUL-terminated message.
        let m = unsafe {
            if data.is_null() || (*data).p_message.is_null() {
                "(no message)".into()
            } else {
                CStr::from_ptr((*data).p_message).to_string_lossy()
            }
        };
        eprintln!("engine's validation messenger: {m}");
    }
    vk::FALSE
}

/// The engine's queue lock: a flag the test's own submissions take too, with counts.
struct QueueLock {
    held: AtomicBool,
    locks: AtomicU32,
    unlocks: AtomicU32,
    misuse: AtomicU32,
}

static LOCK: QueueLock = QueueLock {
    held: AtomicBool::new(false),
    locks: AtomicU32::new(0),
    unlocks: AtomicU32::new(0),
    misuse: AtomicU32::new(0),
};

unsafe extern "C" fn queue_lock(user: *mut c_void) {
    if user != &LOCK as *const QueueLock as *mut c_void {
        LOCK.misuse.fetch_add(1, Ordering::Relaxed);
    }
    // One thread uses the queue at a time; stdgen must never lock twice without unlocking (that would
    // spin for ever here, as it would deadlock an engine's mutex): the test has one thread, so a second
    // lock while held is counted as misuse instead of waited for.
    if LOCK
        .held
        .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
        .is_err()
    {
        LOCK.misuse.fetch_add(1, Ordering::Relaxed);
    }
    LOCK.locks.fetch_add(1, Ordering::Relaxed);
}

unsafe extern "C" fn queue_unlock(user: *mut c_void) {
    if user != &LOCK as *const QueueLock as *mut c_void {
        LOCK.misuse.fetch_add(1, Ordering::Relaxed);
    }
    if !LOCK.held.swap(false, Ordering::Release) {
        LOCK.misuse.fetch_add(1, Ordering::Relaxed);
    }
    LOCK.unlocks.fetch_add(1, Ordering::Relaxed);
}

/// The engine: its instance, device and one compute queue.
struct Engine {
    entry: ash::Entry,
    instance: ash::Instance,
    debug_utils: ash::ext::debug_utils::Instance,
    messenger: vk::DebugUtilsMessengerEXT,
    physical: vk::PhysicalDevice,
    device: ash::Device,
    family: u32,
    families: u32,
    queue: vk::Queue,
}

impl Engine {
    fn new() -> Engine {
        // SAFETY: loading the system loader.
        let entry = unsafe { ash::Entry::load() }.expect("the Vulkan loader");
        let app = vk::ApplicationInfo::default()
            .application_name(c"engine")
            .api_version(vk::API_VERSION_1_2);
        let layers = [c"VK_LAYER_KHRONOS_validation".as_ptr()];
        let exts = [ash::ext::debug_utils::NAME.as_ptr()];
        let mut messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                    | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                    | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(on_message));
        let info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&exts)
            .push_next(&mut messenger_info);
        // SAFETY: valid create info (the validation layer is installed in CI: scripts/setup).
        let instance = unsafe { entry.create_instance(&info, None) }.expect(
            "vkCreateInstance with VK_LAYER_KHRONOS_validation (Debian: vulkan-validationlayers)",
        );
        let debug_utils = ash::ext::debug_utils::Instance::new(&entry, &instance);
        // SAFETY: valid instance with the extension.
        let messenger = unsafe { debug_utils.create_debug_utils_messenger(&messenger_info, None) }
            .expect("vkCreateDebugUtilsMessengerEXT");
        // SAFETY: valid instance.
        let pds = unsafe { instance.enumerate_physical_devices() }.expect("physical devices");
        let (physical, family, families) = pds
            .iter()
            .find_map(|&pd| {
                // SAFETY: pd belongs to the instance.
                let f = unsafe { instance.get_physical_device_queue_family_properties(pd) };
                f.iter()
                    .position(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE))
                    .map(|i| (pd, i as u32, f.len() as u32))
            })
            .expect("a Vulkan device with a compute queue (lavapipe: mesa-vulkan-drivers)");
        let prio = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&prio)];
        // SAFETY: valid create info; no features, no extensions (what stdgen needs).
        let device = unsafe {
            instance.create_device(
                physical,
                &vk::DeviceCreateInfo::default().queue_create_infos(&queues),
                None,
            )
        }
        .expect("vkCreateDevice");
        // SAFETY: queue 0 of the family was created.
        let queue = unsafe { device.get_device_queue(family, 0) };
        Engine {
            entry,
            instance,
            debug_utils,
            messenger,
            physical,
            device,
            family,
            families,
            queue,
        }
    }

    fn desc(&self, with_lock: bool) -> stdgen_vulkan_device {
        let gipa = self.entry.static_fn().get_instance_proc_addr;
        stdgen_vulkan_device {
            struct_size: std::mem::size_of::<stdgen_vulkan_device>() as u32,
            flags: STDGEN_VULKAN_DEBUG_UTILS,
            instance: self.instance.handle().as_raw() as usize as *mut c_void,
            physical_device: self.physical.as_raw() as usize as *mut c_void,
            device: self.device.handle().as_raw() as usize as *mut c_void,
            // SAFETY: the same function type under stdgen's C spelling.
            get_instance_proc_addr: with_lock.then(|| unsafe {
                std::mem::transmute::<
                    vk::PFN_vkGetInstanceProcAddr,
                    unsafe extern "C" fn(
                        *mut c_void,
                        *const std::ffi::c_char,
                    ) -> Option<unsafe extern "C" fn()>,
                >(gipa)
            }),
            api_version: vk::API_VERSION_1_2,
            queue_family_index: self.family,
            queue_index: 0,
            reserved: 0,
            queue_lock: with_lock.then_some(queue_lock as unsafe extern "C" fn(*mut c_void)),
            queue_unlock: with_lock.then_some(queue_unlock as unsafe extern "C" fn(*mut c_void)),
            queue_lock_user_data: &LOCK as *const QueueLock as *mut c_void,
        }
    }

    fn memory_type(&self, bits: u32, flags: vk::MemoryPropertyFlags) -> u32 {
        // SAFETY: physical device of the instance.
        let p = unsafe {
            self.instance
                .get_physical_device_memory_properties(self.physical)
        };
        (0..p.memory_type_count)
            .find(|&i| {
                bits & (1 << i) != 0 && p.memory_types[i as usize].property_flags.contains(flags)
            })
            .expect("a host-visible coherent memory type")
    }

    /// A host-visible buffer of `size` bytes (TRANSFER_DST | TRANSFER_SRC).
    fn host_buffer(&self, size: u64) -> (vk::Buffer, vk::DeviceMemory) {
        let d = &self.device;
        // SAFETY: valid create info.
        let b = unsafe {
            d.create_buffer(
                &vk::BufferCreateInfo::default()
                    .size(size)
                    .usage(vk::BufferUsageFlags::TRANSFER_DST | vk::BufferUsageFlags::TRANSFER_SRC),
                None,
            )
        }
        .expect("vkCreateBuffer");
        // SAFETY: a buffer of this device.
        let req = unsafe { d.get_buffer_memory_requirements(b) };
        let ty = self.memory_type(
            req.memory_type_bits,
            vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT,
        );
        // SAFETY: valid allocation, bound once.
        let m = unsafe {
            let m = d
                .allocate_memory(
                    &vk::MemoryAllocateInfo::default()
                        .allocation_size(req.size)
                        .memory_type_index(ty),
                    None,
                )
                .expect("vkAllocateMemory");
            d.bind_buffer_memory(b, m, 0).expect("vkBindBufferMemory");
            m
        };
        (b, m)
    }

    /// Records `f` into a one-time command buffer, submits it under the engine's queue lock and waits.
    fn run(&self, f: impl FnOnce(&ash::Device, vk::CommandBuffer)) {
        let d = &self.device;
        // SAFETY: plain object creation, recording, one submission waited for, then destruction.
        unsafe {
            let pool = d
                .create_command_pool(
                    &vk::CommandPoolCreateInfo::default().queue_family_index(self.family),
                    None,
                )
                .expect("vkCreateCommandPool");
            let cmd = d
                .allocate_command_buffers(
                    &vk::CommandBufferAllocateInfo::default()
                        .command_pool(pool)
                        .level(vk::CommandBufferLevel::PRIMARY)
                        .command_buffer_count(1),
                )
                .expect("vkAllocateCommandBuffers")[0];
            d.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default())
                .expect("vkBeginCommandBuffer");
            f(d, cmd);
            let to_host = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .dst_access_mask(vk::AccessFlags::HOST_READ)];
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &to_host,
                &[],
                &[],
            );
            d.end_command_buffer(cmd).expect("vkEndCommandBuffer");
            let fence = d
                .create_fence(&vk::FenceCreateInfo::default(), None)
                .expect("vkCreateFence");
            let cmds = [cmd];
            queue_lock(&LOCK as *const QueueLock as *mut c_void);
            let r = d.queue_submit(
                self.queue,
                &[vk::SubmitInfo::default().command_buffers(&cmds)],
                fence,
            );
            queue_unlock(&LOCK as *const QueueLock as *mut c_void);
            r.expect("vkQueueSubmit");
            d.wait_for_fences(&[fence], true, u64::MAX)
                .expect("vkWaitForFences");
            d.destroy_fence(fence, None);
            d.destroy_command_pool(pool, None);
        }
    }

    /// The bytes of a host buffer.
    fn read(&self, m: vk::DeviceMemory, size: u64) -> Vec<u8> {
        // SAFETY: host-visible coherent memory of at least `size` bytes, not in use by the device.
        unsafe {
            let p = self
                .device
                .map_memory(m, 0, size, vk::MemoryMapFlags::empty())
                .expect("vkMapMemory");
            let v = std::slice::from_raw_parts(p as *const u8, size as usize).to_vec();
            self.device.unmap_memory(m);
            v
        }
    }

    fn free(&self, b: vk::Buffer, m: vk::DeviceMemory) {
        // SAFETY: idle objects of this device.
        unsafe {
            self.device.destroy_buffer(b, None);
            self.device.free_memory(m, None);
        }
    }

    /// Reads a handed-out buffer back through the engine's own command buffer.
    fn read_buffer(&self, buffer: vk::Buffer, size: u64) -> Vec<u8> {
        let (host, mem) = self.host_buffer(size);
        self.run(|d, cmd| {
            let region = [vk::BufferCopy {
                src_offset: 0,
                dst_offset: 0,
                size,
            }];
            // SAFETY: both buffers live and `size` long.
            unsafe { d.cmd_copy_buffer(cmd, buffer, host, &region) };
        });
        let v = self.read(mem, size);
        self.free(host, mem);
        v
    }

    /// Reads a handed-out RGBA8 image (in SHADER_READ_ONLY_OPTIMAL) back, leaving it in that layout.
    fn read_image(&self, image: vk::Image, w: u32, h: u32, texel: u64) -> Vec<u8> {
        let size = w as u64 * h as u64 * texel;
        let (host, mem) = self.host_buffer(size);
        let range = vk::ImageSubresourceRange {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            base_mip_level: 0,
            level_count: 1,
            base_array_layer: 0,
            layer_count: 1,
        };
        self.run(|d, cmd| {
            let to_src = [vk::ImageMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::empty())
                .dst_access_mask(vk::AccessFlags::TRANSFER_READ)
                .old_layout(vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL)
                .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(range)];
            let back = [vk::ImageMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::TRANSFER_READ)
                .dst_access_mask(vk::AccessFlags::empty())
                .old_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
                .new_layout(vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(range)];
            let region = [vk::BufferImageCopy {
                buffer_offset: 0,
                buffer_row_length: 0,
                buffer_image_height: 0,
                image_subresource: vk::ImageSubresourceLayers {
                    aspect_mask: vk::ImageAspectFlags::COLOR,
                    mip_level: 0,
                    base_array_layer: 0,
                    layer_count: 1,
                },
                image_offset: vk::Offset3D::default(),
                image_extent: vk::Extent3D {
                    width: w,
                    height: h,
                    depth: 1,
                },
            }];
            // SAFETY: live image and buffer; layouts as stdgen documents and back.
            unsafe {
                d.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::TOP_OF_PIPE,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::DependencyFlags::empty(),
                    &[],
                    &[],
                    &to_src,
                );
                d.cmd_copy_image_to_buffer(
                    cmd,
                    image,
                    vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                    host,
                    &region,
                );
                d.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                    vk::DependencyFlags::empty(),
                    &[],
                    &[],
                    &back,
                );
            }
        });
        let v = self.read(mem, size);
        self.free(host, mem);
        v
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        // SAFETY: everything made on the device was destroyed by its owner (the test or stdgen).
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
            self.debug_utils
                .destroy_debug_utils_messenger(self.messenger, None);
            self.instance.destroy_instance(None);
        }
    }
}

fn context_desc() -> stdgen_context_desc {
    stdgen_context_desc {
        struct_size: std::mem::size_of::<stdgen_context_desc>() as u32,
        abi_version: STDGEN_ABI_VERSION,
        device_index: -1,
        flags: STDGEN_CONTEXT_VALIDATION,
    }
}

fn create_with(
    d: &stdgen_context_desc,
    v: &stdgen_vulkan_device,
) -> Result<*mut stdgen_context, (u32, String)> {
    let mut ctx = std::ptr::null_mut();
    // SAFETY: valid descriptors and out pointer.
    match unsafe { stdgen_context_create_vulkan(d, v, &mut ctx) } {
        0 => Ok(ctx),
        s => {
            assert!(ctx.is_null(), "written on failure");
            Err((s, message()))
        }
    }
}

fn create(v: &stdgen_vulkan_device) -> Result<*mut stdgen_context, (u32, String)> {
    create_with(&context_desc(), v)
}

fn refused(v: &stdgen_vulkan_device, status: u32, needle: &str) {
    match create(v) {
        Ok(ctx) => {
            // SAFETY: a live context.
            unsafe { stdgen_context_destroy(ctx) };
            panic!("accepted a vulkan_device that should be refused with '{needle}'");
        }
        Err((s, m)) => {
            assert_eq!(s, status, "{m}");
            assert!(m.contains(needle), "'{m}' does not name '{needle}'");
        }
    }
}

fn generate(ctx: *mut stdgen_context) -> *mut stdgen_result {
    // SAFETY: all-zero is a valid generate descriptor (defaults).
    let zero: stdgen_generate_desc = unsafe { std::mem::zeroed() };
    let d = stdgen_generate_desc {
        struct_size: std::mem::size_of::<stdgen_generate_desc>() as u32,
        grid_x: 48,
        grid_y: 48,
        grid_z: 64,
        layers: STDGEN_LAYER_BODY,
        texture_size: 128,
        triangles: [3000; 5],
        ..zero
    };
    let mut out = std::ptr::null_mut();
    // SAFETY: live context, valid descriptor and out pointer.
    let st = unsafe { stdgen_generate_reference(ctx, &d, &mut out) };
    assert_eq!(st, 0, "{}", message());
    out
}

fn layer_view(r: *const stdgen_result) -> stdgen_layer_view {
    // SAFETY: all-zero is valid; the library fills it.
    let mut v: stdgen_layer_view = unsafe { std::mem::zeroed() };
    v.struct_size = std::mem::size_of::<stdgen_layer_view>() as u32;
    // SAFETY: live result, writable view.
    assert_eq!(
        unsafe { stdgen_result_layer(r, 0, &mut v) },
        0,
        "{}",
        message()
    );
    v
}

fn hand_out_buffer(
    ctx: *mut stdgen_context,
    r: *const stdgen_result,
) -> Result<stdgen_vk_layer_buffer, (u32, String)> {
    // SAFETY: all-zero is valid; the library fills it.
    let mut b: stdgen_vk_layer_buffer = unsafe { std::mem::zeroed() };
    b.struct_size = std::mem::size_of::<stdgen_vk_layer_buffer>() as u32;
    // SAFETY: live context and result, writable out-struct.
    match unsafe { stdgen_result_layer_vk_buffer(ctx, r, 0, &mut b) } {
        0 => Ok(b),
        s => Err((s, message())),
    }
}

/// `n` bytes of the array at `p`.
fn bytes<T>(p: *const T, count: usize) -> &'static [u8] {
    assert!(!p.is_null());
    // SAFETY: the result outlives every use in this test; `count` elements of T.
    unsafe { std::slice::from_raw_parts(p as *const u8, count * std::mem::size_of::<T>()) }
}

/// Hands layer 0 out, reads it back through the engine and compares it with the layer view.
fn check_layer_buffer(e: &Engine, ctx: *mut stdgen_context, r: *const stdgen_result) {
    let v = layer_view(r);
    let b = hand_out_buffer(ctx, r).unwrap_or_else(|(s, m)| panic!("hand-out refused ({s}): {m}"));
    assert_eq!(
        (b.vertex_count, b.index_count),
        (v.vertex_count, v.index_count)
    );
    assert!(v.vertex_count > 100 && v.has_uvs == 1 && v.has_textures == 1);
    let got = e.read_buffer(vk::Buffer::from_raw(b.buffer), b.size);
    let nv = v.vertex_count as usize;
    let arrays: [(&str, u64, &[u8]); 6] = [
        ("positions", b.positions_offset, bytes(v.positions, nv * 3)),
        ("normals", b.normals_offset, bytes(v.normals, nv * 3)),
        ("colors", b.colors_offset, bytes(v.colors, nv * 4)),
        ("uvs", b.uvs_offset, bytes(v.uvs, nv * 2)),
        ("tangents", b.tangents_offset, bytes(v.tangents, nv * 4)),
        (
            "indices",
            b.indices_offset,
            bytes(v.indices, v.index_count as usize),
        ),
    ];
    for (name, off, want) in arrays {
        assert!(off != 0 || name == "positions", "{name} missing");
        assert_eq!(off % 256, 0, "{name} offset {off}");
        let end = off as usize + want.len();
        assert!(
            end as u64 <= b.size,
            "{name} ends at {end}, buffer has {}",
            b.size
        );
        assert!(
            got[off as usize..end] == *want,
            "{name}: the VkBuffer's bytes differ from the layer view's"
        );
    }
    e.free(
        vk::Buffer::from_raw(b.buffer),
        vk::DeviceMemory::from_raw(b.memory),
    );
}

#[test]
fn ffi_external_device_runs_on_the_engines_device_and_hands_out_buffers_and_images() {
    let e = Engine::new();

    // Refusals first (nothing is created on the device by them).
    let good = e.desc(true);
    refused(
        &stdgen_vulkan_device {
            queue_family_index: e.families,
            ..good
        },
        STDGEN_STATUS_INVALID_ARGUMENT,
        &format!(
            "queue_family_index {} is out of range (the device has {}",
            e.families, e.families
        ),
    );
    refused(
        &stdgen_vulkan_device {
            queue_index: 1,
            ..good
        },
        STDGEN_STATUS_INVALID_ARGUMENT,
        &format!(
            "queue_index 1 is out of range (queue family {} has 1 queues)",
            e.family
        ),
    );
    refused(
        &stdgen_vulkan_device {
            api_version: vk::API_VERSION_1_0,
            ..good
        },
        STDGEN_STATUS_NO_DEVICE,
        "api_version 1.0.0 is below Vulkan 1.1",
    );
    refused(
        &stdgen_vulkan_device {
            queue_unlock: None,
            ..good
        },
        STDGEN_STATUS_INVALID_ARGUMENT,
        "queue_lock is set but queue_unlock is NULL",
    );
    refused(
        &stdgen_vulkan_device {
            device: std::ptr::null_mut(),
            ..good
        },
        STDGEN_STATUS_NULL_POINTER,
        "vulkan->device is NULL",
    );
    refused(
        &stdgen_vulkan_device { flags: 6, ..good },
        STDGEN_STATUS_INVALID_ARGUMENT,
        "unknown bits 0x6",
    );
    refused(
        &stdgen_vulkan_device {
            struct_size: STDGEN_VULKAN_DEVICE_SIZE_V2 - 8,
            ..good
        },
        STDGEN_STATUS_STRUCT_SIZE,
        "STDGEN_VULKAN_DEVICE_SIZE_V2",
    );
    let d = stdgen_context_desc {
        device_index: 0,
        ..context_desc()
    };
    let (s, m) = create_with(&d, &good).map(|_| ()).unwrap_err();
    assert_eq!(s, STDGEN_STATUS_INVALID_ARGUMENT, "{m}");
    assert!(m.contains("device_index 0 with a vulkan device"), "{m}");
    let mut ctx = std::ptr::null_mut();
    // SAFETY: a valid descriptor, a NULL device description, a writable out pointer.
    let st = unsafe { stdgen_context_create_vulkan(&context_desc(), std::ptr::null(), &mut ctx) };
    assert_eq!(
        (st, message().as_str()),
        (STDGEN_STATUS_NULL_POINTER, "null pointer: vulkan is NULL")
    );
    assert!(ctx.is_null());

    // With the lock callbacks and the engine's vkGetInstanceProcAddr.
    let ctx = create(&good).unwrap_or_else(|(s, m)| panic!("refused ({s}): {m}"));
    let r = generate(ctx);
    assert!(
        LOCK.locks.load(Ordering::Relaxed) > 0,
        "the queue lock was never called"
    );
    check_layer_buffer(&e, ctx, r);
    let v = layer_view(r);
    for (index, format) in [
        (v.base_color_texture, vk::Format::R8G8B8A8_SRGB),
        (v.normal_texture, vk::Format::R8G8B8A8_UNORM),
    ] {
        // SAFETY: all-zero is valid; the library fills them.
        let mut t: stdgen_texture_view = unsafe { std::mem::zeroed() };
        t.struct_size = std::mem::size_of::<stdgen_texture_view>() as u32;
        // SAFETY: live result, writable view.
        assert_eq!(
            unsafe { stdgen_result_texture(r, index, &mut t) },
            0,
            "{}",
            message()
        );
        // SAFETY: as above.
        let mut img: stdgen_vk_image = unsafe { std::mem::zeroed() };
        img.struct_size = std::mem::size_of::<stdgen_vk_image>() as u32;
        // SAFETY: live context and result, writable out-struct.
        let st = unsafe { stdgen_result_texture_vk_image(ctx, r, index, &mut img) };
        assert_eq!(st, 0, "{}", message());
        assert_eq!((img.width, img.height), (t.width, t.height));
        assert_eq!(
            img.format,
            format.as_raw() as u32,
            "texture {index} (kind {})",
            t.kind
        );
        assert_eq!(
            img.layout,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL.as_raw() as u32
        );
        let got = e.read_image(vk::Image::from_raw(img.image), img.width, img.height, 4);
        let want = bytes(t.pixels, (t.row_stride * t.height) as usize);
        assert_eq!(t.row_stride, t.width * 4);
        assert!(
            got == want,
            "texture {index}: the VkImage's texels differ from the texture view's"
        );
        // SAFETY: idle objects the test was handed.
        unsafe {
            e.device.destroy_image(vk::Image::from_raw(img.image), None);
            e.device
                .free_memory(vk::DeviceMemory::from_raw(img.memory), None);
        }
    }
    // Out-of-range texture: named, nothing written.
    // SAFETY: as above.
    let mut img: stdgen_vk_image = unsafe { std::mem::zeroed() };
    img.struct_size = std::mem::size_of::<stdgen_vk_image>() as u32;
    // SAFETY: live context and result, writable out-struct.
    let st = unsafe { stdgen_result_texture_vk_image(ctx, r, 99, &mut img) };
    assert_eq!(st, STDGEN_STATUS_INVALID_ARGUMENT);
    assert!(
        message().contains("texture index 99 out of range"),
        "{}",
        message()
    );
    assert_eq!(img.image, 0, "written on failure");
    // SAFETY: live handles, destroyed once.
    unsafe { stdgen_context_destroy(ctx) };
    let (locks, unlocks) = (
        LOCK.locks.load(Ordering::Relaxed),
        LOCK.unlocks.load(Ordering::Relaxed),
    );
    assert_eq!(locks, unlocks, "queue lock calls unbalanced");
    assert_eq!(
        LOCK.misuse.load(Ordering::Relaxed),
        0,
        "nested lock, stray unlock or wrong user pointer"
    );
    assert!(!LOCK.held.load(Ordering::Relaxed));
    eprintln!("queue lock: {locks} lock/unlock pairs (stdgen's and the test's own submissions)");

    // Without callbacks, with the loader's vkGetInstanceProcAddr and no debug-utils flag.
    let bare = stdgen_vulkan_device {
        flags: 0,
        ..e.desc(false)
    };
    let before = LOCK.locks.load(Ordering::Relaxed);
    let ctx2 = create(&bare).unwrap_or_else(|(s, m)| panic!("refused ({s}): {m}"));
    // The result (made on the first context) holds no device memory: any context can hand it out.
    check_layer_buffer(&e, ctx2, r);
    // check_layer_buffer's own read-back takes the lock once (one submission); stdgen took none.
    assert_eq!(
        LOCK.locks.load(Ordering::Relaxed),
        before + 1,
        "stdgen called a lock it was not given"
    );
    // SAFETY: live handle, destroyed once.
    unsafe { stdgen_context_destroy(ctx2) };

    // A context on stdgen's own device hands nothing out (the caller has no handle of that device).
    let mut own = std::ptr::null_mut();
    // SAFETY: a valid descriptor and out pointer.
    let st = unsafe { stdgen_context_create(&context_desc(), &mut own) };
    assert_eq!(st, 0, "{}", message());
    let (s, m) = hand_out_buffer(own, r).unwrap_err();
    assert_eq!(s, STDGEN_STATUS_INVALID_ARGUMENT, "{m}");
    assert!(m.contains("stdgen's own Vulkan device"), "{m}");
    // SAFETY: live handles, destroyed once.
    unsafe {
        stdgen_context_destroy(own);
        stdgen_result_destroy(r);
    }

    // The engine's device still works after stdgen is gone.
    let (b, m) = e.host_buffer(64);
    e.run(|d, cmd| {
        // SAFETY: a live buffer of 64 bytes.
        unsafe { d.cmd_fill_buffer(cmd, b, 0, 64, 0x5754_4447) };
    });
    let got = e.read(m, 64);
    assert!(
        got.chunks(4).all(|w| w == 0x5754_4447u32.to_ne_bytes()),
        "{got:?}"
    );
    e.free(b, m);
    assert_eq!(
        MESSAGES.load(Ordering::Relaxed),
        0,
        "validation messages while stdgen ran (see stderr)"
    );
    drop(e);
    assert_eq!(
        MESSAGES.load(Ordering::Relaxed),
        0,
        "validation messages at the device's destruction: something made on it was not destroyed"
    );
}
