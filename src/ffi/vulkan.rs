//! The engine's own Vulkan device (`stdgen_vulkan_device`, passed to `stdgen_context_create_vulkan`)
//! and results handed out as `VkBuffer` / `VkImage` on it.
//!
//! The Vulkan objects go through the header as `void *` (dispatchable handles) and `uint64_t`
//! (non-dispatchable ones), so that stdgen.h needs no vulkan.h.

use super::{
    abi_struct, boundary, handle, null, out_size, stdgen_context, stdgen_result_texture,
    stdgen_status, stdgen_texture_view, write_out, Failure, STDGEN_COLOR_SPACE_LINEAR,
    STDGEN_COLOR_SPACE_SRGB, STDGEN_STATUS_INVALID_ARGUMENT, STDGEN_TEXTURE_FORMAT_R8,
    STDGEN_TEXTURE_FORMAT_RGBA8, STDGEN_TEXTURE_VIEW_SIZE_V2,
};
use crate::gpu::{ExternalDevice, Gpu, QueueLock};
use crate::Error;
use ash::vk::{self, Handle};
use std::ffi::{c_char, c_void, CStr};

/// Minimum (first) layout size of `stdgen_vulkan_device`; see `STDGEN_CONTEXT_DESC_SIZE_V2`.
pub const STDGEN_VULKAN_DEVICE_SIZE_V2: u32 = 80;
/// Minimum (first) layout size of `stdgen_vk_layer_buffer`; see `STDGEN_CONTEXT_DESC_SIZE_V2`.
pub const STDGEN_VK_LAYER_BUFFER_SIZE_V2: u32 = 88;
/// Minimum (first) layout size of `stdgen_vk_image`; see `STDGEN_CONTEXT_DESC_SIZE_V2`.
pub const STDGEN_VK_IMAGE_SIZE_V2: u32 = 40;

/// `stdgen_vulkan_device.flags`: the engine enabled `VK_EXT_debug_utils` on its instance. stdgen then gives
/// its Vulkan objects debug names and, on a context created with `STDGEN_CONTEXT_VALIDATION` (or
/// `STDGEN_VALIDATION=1`), registers a messenger of its own on the instance that counts validation
/// warnings and errors (every message of the instance, the engine's own included) into stdgen's log; it
/// is destroyed with the context. Without this flag stdgen adds nothing to the engine's instance (it cannot
/// add layers to an instance it did not create): the engine's own messenger sees stdgen's messages.
pub const STDGEN_VULKAN_DEBUG_UTILS: u32 = 1 << 0;

/// `PFN_vkGetInstanceProcAddr` (VKAPI_CALL is the C calling convention on every platform but 32-bit
/// Windows, which stdgen does not support).
pub type stdgen_vk_get_instance_proc_addr = Option<
    unsafe extern "C" fn(
        instance: *mut c_void,
        name: *const c_char,
    ) -> Option<unsafe extern "C" fn()>,
>;

/// The engine's queue lock or unlock callback, called with `queue_lock_user_data`.
pub type stdgen_queue_lock_fn = Option<unsafe extern "C" fn(user_data: *mut c_void)>;

/// The engine's Vulkan device, for `stdgen_context_create_vulkan`. Zero-initialise, set
/// `struct_size = sizeof(stdgen_vulkan_device)`, then the handles.
///
/// stdgen needs Vulkan 1.1 (instance as created and device), a queue family with compute, and subgroup
/// operations (basic, arithmetic, ballot) in compute shaders; it needs no device feature and no device
/// extension. The context allocates its memory, pipelines and per-call command pools on the device and
/// destroys them when the context (and every model and job made from it) is destroyed; it never destroys
/// the engine's instance or device, which must outlive the context. It submits to the one queue given,
/// and waits for each of its submissions with a fence of its own before the call returns.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_vulkan_device {
    /// `sizeof(stdgen_vulkan_device)`; at least `STDGEN_VULKAN_DEVICE_SIZE_V2`.
    pub struct_size: u32,
    /// `STDGEN_VULKAN_*` flags.
    pub flags: u32,
    /// `VkInstance`.
    pub instance: *mut c_void,
    /// `VkPhysicalDevice` the device was created from.
    pub physical_device: *mut c_void,
    /// `VkDevice`.
    pub device: *mut c_void,
    /// The instance's `vkGetInstanceProcAddr` (an engine that loads Vulkan itself passes its own); NULL =
    /// the system loader's (libvulkan.so.1).
    pub get_instance_proc_addr: stdgen_vk_get_instance_proc_addr,
    /// `VkApplicationInfo.apiVersion` the instance was created with (`VK_MAKE_API_VERSION`; 0 means 1.0 and
    /// is refused, like 1.0).
    pub api_version: u32,
    /// A queue family of the device with `VK_QUEUE_COMPUTE_BIT`.
    pub queue_family_index: u32,
    /// A queue of that family the device was created with (`VkDeviceQueueCreateInfo.queueCount` > index).
    pub queue_index: u32,
    /// Zero.
    pub reserved: u32,
    /// Optional: called before every `vkQueueSubmit` stdgen makes on the queue (Vulkan requires queue
    /// access to be externally synchronised: pass the engine's queue mutex). Set both or neither. Called
    /// from whichever thread runs the stdgen call or job; never held while stdgen waits for a fence.
    pub queue_lock: stdgen_queue_lock_fn,
    /// Optional: called after every such submit, once per `queue_lock`, also when the submit failed.
    pub queue_unlock: stdgen_queue_lock_fn,
    /// Passed to `queue_lock` and `queue_unlock`.
    pub queue_lock_user_data: *mut c_void,
}
abi_struct!(stdgen_vulkan_device, STDGEN_VULKAN_DEVICE_SIZE_V2, queue_lock_user_data: *mut c_void);

/// Opens a `Gpu` on the engine's device described by `d`.
///
/// # Safety
/// The handles in `d` are live and outlive the returned `Gpu` (the header's contract).
pub(crate) unsafe fn open(
    d: &stdgen_vulkan_device,
    validation: Option<bool>,
) -> Result<Gpu, Failure> {
    if d.instance.is_null() {
        return Err(null("vulkan->instance"));
    }
    if d.physical_device.is_null() {
        return Err(null("vulkan->physical_device"));
    }
    if d.device.is_null() {
        return Err(null("vulkan->device"));
    }
    let unknown = d.flags & !STDGEN_VULKAN_DEBUG_UTILS;
    if unknown != 0 {
        return Err(Error::invalid(format!(
            "vulkan->flags has unknown bits {unknown:#x} (known: STDGEN_VULKAN_DEBUG_UTILS)"
        ))
        .into());
    }
    let queue_lock = match (d.queue_lock, d.queue_unlock) {
        (Some(lock), Some(unlock)) => Some(QueueLock {
            lock,
            unlock,
            user: d.queue_lock_user_data,
        }),
        (None, None) => None,
        (l, _) => {
            return Err(Error::invalid(format!(
                "vulkan->{} is set but {} is NULL: set both queue callbacks or neither",
                if l.is_some() {
                    "queue_lock"
                } else {
                    "queue_unlock"
                },
                if l.is_some() {
                    "queue_unlock"
                } else {
                    "queue_lock"
                },
            ))
            .into())
        }
    };
    let ext = ExternalDevice {
        instance: vk::Instance::from_raw(d.instance as usize as u64),
        physical_device: vk::PhysicalDevice::from_raw(d.physical_device as usize as u64),
        device: vk::Device::from_raw(d.device as usize as u64),
        queue_family_index: d.queue_family_index,
        queue_index: d.queue_index,
        // SAFETY: the same function type; VKAPI_CALL is the C convention on the supported platforms.
        get_instance_proc_addr: d.get_instance_proc_addr.map(|f| unsafe {
            std::mem::transmute::<
                unsafe extern "C" fn(*mut c_void, *const c_char) -> Option<unsafe extern "C" fn()>,
                vk::PFN_vkGetInstanceProcAddr,
            >(f)
        }),
        api_version: d.api_version,
        debug_utils: d.flags & STDGEN_VULKAN_DEBUG_UTILS != 0,
        queue_lock,
    };
    // SAFETY: per this function's contract.
    Ok(unsafe { Gpu::from_external(&ext, validation) }?)
}

/// A layer handed out as one `VkBuffer` (usage VERTEX_BUFFER | INDEX_BUFFER | STORAGE_BUFFER |
/// TRANSFER_SRC | TRANSFER_DST) with one dedicated `VkDeviceMemory`, holding the arrays of
/// `stdgen_layer_view` (same values, same tightly packed formats) at the offsets below (each a multiple of
/// 256). The caller owns both handles: destroy with `vkDestroyBuffer(device, buffer)` then
/// `vkFreeMemory(device, memory)`, before or after destroying the context, but before destroying the
/// device.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_vk_layer_buffer {
    /// Set by the caller to `sizeof(stdgen_vk_layer_buffer)` (at least `STDGEN_VK_LAYER_BUFFER_SIZE_V2`);
    /// stdgen sets it to the number of bytes it filled.
    pub struct_size: u32,
    /// Vertex count.
    pub vertex_count: u32,
    /// Index count (3 per triangle, counter-clockwise front faces).
    pub index_count: u32,
    /// Zero.
    pub reserved: u32,
    /// `VkBuffer`.
    pub buffer: u64,
    /// `VkDeviceMemory` bound to it at offset 0.
    pub memory: u64,
    /// Buffer size in bytes.
    pub size: u64,
    /// `vertex_count * 3` floats (`VK_FORMAT_R32G32B32_SFLOAT`, stride 12).
    pub positions_offset: u64,
    /// `vertex_count * 3` floats.
    pub normals_offset: u64,
    /// `vertex_count * 4` floats (RGBA in [0,1]).
    pub colors_offset: u64,
    /// `vertex_count * 2` floats, or 0 when the layer has no UVs (only `positions` start at 0).
    pub uvs_offset: u64,
    /// `vertex_count * 4` floats, or 0 when the layer has no baked textures.
    pub tangents_offset: u64,
    /// `index_count` `uint32_t` (`VK_INDEX_TYPE_UINT32`).
    pub indices_offset: u64,
}
abi_struct!(stdgen_vk_layer_buffer, STDGEN_VK_LAYER_BUFFER_SIZE_V2, indices_offset: u64);

/// A texture handed out as a `VkImage` (2-D, one mip level and layer, optimal tiling, usage SAMPLED |
/// TRANSFER_SRC | TRANSFER_DST) with one dedicated `VkDeviceMemory`. The caller owns both handles: destroy
/// with `vkDestroyImage` then `vkFreeMemory` (before destroying the device).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct stdgen_vk_image {
    /// Set by the caller to `sizeof(stdgen_vk_image)` (at least `STDGEN_VK_IMAGE_SIZE_V2`); stdgen sets it
    /// to the number of bytes it filled.
    pub struct_size: u32,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// `VkFormat`: `VK_FORMAT_R8G8B8A8_SRGB` (43) for sRGB colour, `VK_FORMAT_R8G8B8A8_UNORM` (37) for
    /// linear data such as normal maps, `VK_FORMAT_R8_UNORM` (9) for one-channel textures.
    pub format: u32,
    /// `VkImage`.
    pub image: u64,
    /// `VkDeviceMemory` bound to it at offset 0.
    pub memory: u64,
    /// `VkImageLayout` the image is in: `VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL` (5).
    pub layout: u32,
    /// Zero.
    pub reserved: u32,
}
abi_struct!(stdgen_vk_image, STDGEN_VK_IMAGE_SIZE_V2, reserved: u32);

/// The context's device, when it is the engine's.
fn engine_gpu(ctx: &stdgen_context) -> Result<&Gpu, Failure> {
    if ctx.gpu.owns_device() {
        return Err(Failure(
            STDGEN_STATUS_INVALID_ARGUMENT,
            "the context runs on stdgen's own Vulkan device, of which the caller has no handle: create it with stdgen_context_create_vulkan to get VkBuffer / VkImage handles".into(),
        ));
    }
    Ok(&ctx.gpu)
}

const ALIGN: u64 = 256;

/// Hands layer `index` of `result` out as a new `VkBuffer` on the context's device (the engine's), filled
/// and ready: stdgen waited for its upload; its writes are made visible to every later command submitted
/// to the context's queue (a memory barrier to `VK_PIPELINE_STAGE_ALL_COMMANDS_BIT` ends the upload). The
/// buffer is `VK_SHARING_MODE_EXCLUSIVE`, last used on the context's queue family: an engine using it on
/// another family does the acquire half of a queue family ownership transfer first. Writes `*out` only on
/// success (see `stdgen_vk_layer_buffer` for who frees what).
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (index out of range; an empty layer; a context
/// on stdgen's own device), OUT_OF_MEMORY, DEVICE_ERROR, DEVICE_LOST, INTERNAL.
/// Thread-safe (the queue lock serialises the submission with the engine's).
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_layer_vk_buffer(
    ctx: *const stdgen_context,
    result: *const super::stdgen_result,
    index: u32,
    out: *mut stdgen_vk_layer_buffer,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let ctx = unsafe { handle(ctx, "ctx") }?;
        // SAFETY: per the header.
        let r = unsafe { handle(result, "result") }?;
        // SAFETY: per the header the caller set struct_size in *out.
        let n = unsafe { out_size(out, "out") }?;
        let gpu = engine_gpu(ctx)?;
        let l = r.layer(index)?;
        let m = &l.mesh;
        if m.positions.is_empty() || m.indices.is_empty() {
            return Err(Error::invalid(format!(
                "layer {index} ('{}') is empty: there is nothing to hand out",
                l.layer.name()
            ))
            .into());
        }
        let mut data: Vec<u8> = Vec::new();
        let mut put = |bytes: &[u8]| -> u64 {
            let off = (data.len() as u64).div_ceil(ALIGN) * ALIGN;
            data.resize(off as usize, 0);
            data.extend_from_slice(bytes);
            off
        };
        let positions_offset = put(bytemuck::cast_slice(&m.positions));
        let normals_offset = put(bytemuck::cast_slice(&m.normals));
        let colors_offset = put(bytemuck::cast_slice(&m.colors));
        let uvs_offset = if !m.uvs.is_empty() && m.uvs.len() == m.positions.len() {
            put(bytemuck::cast_slice(&m.uvs))
        } else {
            0
        };
        let tangents_offset = match super::layer_tangents(l) {
            Some(t) => put(bytemuck::cast_slice(t)),
            None => 0,
        };
        let indices_offset = put(bytemuck::cast_slice(&m.indices));
        let usage = vk::BufferUsageFlags::VERTEX_BUFFER
            | vk::BufferUsageFlags::INDEX_BUFFER
            | vk::BufferUsageFlags::STORAGE_BUFFER
            | vk::BufferUsageFlags::TRANSFER_SRC;
        let name = format!("stdgen layer {index} ({})", l.layer.name());
        let b = gpu.hand_out_buffer(&name, &data, usage)?;
        let v = stdgen_vk_layer_buffer {
            struct_size: 0,
            vertex_count: m.positions.len() as u32,
            index_count: m.indices.len() as u32,
            reserved: 0,
            buffer: b.buffer.as_raw(),
            memory: b.memory.as_raw(),
            size: b.size,
            positions_offset,
            normals_offset,
            colors_offset,
            uvs_offset,
            tangents_offset,
            indices_offset,
        };
        // SAFETY: out holds n bytes (checked by out_size).
        unsafe { write_out(out, v, n) };
        Ok(())
    })
}

/// Hands texture `index` of `result` (as `stdgen_result_texture` numbers them) out as a new `VkImage` on
/// the context's device (the engine's), in `VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL`, with the format its
/// colour space asks for (see `stdgen_vk_image.format`). Ready and synchronised as in
/// `stdgen_result_layer_vk_buffer` (the layout transition is part of the upload stdgen waited for;
/// exclusive to the context's queue family). Writes `*out` only on success.
///
/// Statuses: OK, NULL_POINTER, STRUCT_SIZE, INVALID_ARGUMENT (index out of range; a format the device
/// cannot sample with optimal tiling; a context on stdgen's own device), OVER_BUDGET (larger than the
/// device's maxImageDimension2D), OUT_OF_MEMORY, DEVICE_ERROR, DEVICE_LOST, INTERNAL.
/// Thread-safe (the queue lock serialises the submission with the engine's).
#[no_mangle]
pub unsafe extern "C" fn stdgen_result_texture_vk_image(
    ctx: *const stdgen_context,
    result: *const super::stdgen_result,
    index: u32,
    out: *mut stdgen_vk_image,
) -> stdgen_status {
    boundary(|| {
        // SAFETY: per the header.
        let ctx = unsafe { handle(ctx, "ctx") }?;
        if result.is_null() {
            return Err(null("result"));
        }
        // SAFETY: per the header the caller set struct_size in *out.
        let n = unsafe { out_size(out, "out") }?;
        let gpu = engine_gpu(ctx)?;
        // SAFETY: all-zero is a valid view; the library fills it.
        let mut t: stdgen_texture_view = unsafe { std::mem::zeroed() };
        t.struct_size = STDGEN_TEXTURE_VIEW_SIZE_V2;
        // SAFETY: a live result (per the header) and a writable view of its declared size.
        let st = unsafe { stdgen_result_texture(result, index, &mut t) };
        if st != super::STDGEN_STATUS_OK {
            // SAFETY: the message of the failure just set on this thread.
            let msg = unsafe { CStr::from_ptr(super::stdgen_last_error_message()) }
                .to_string_lossy()
                .into_owned();
            return Err(Failure(st, msg));
        }
        let (format, texel) = match (t.format, t.color_space) {
            (STDGEN_TEXTURE_FORMAT_RGBA8, STDGEN_COLOR_SPACE_SRGB) => {
                (vk::Format::R8G8B8A8_SRGB, 4)
            }
            (STDGEN_TEXTURE_FORMAT_RGBA8, STDGEN_COLOR_SPACE_LINEAR) => {
                (vk::Format::R8G8B8A8_UNORM, 4)
            }
            (STDGEN_TEXTURE_FORMAT_R8, _) => (vk::Format::R8_UNORM, 1),
            (f, c) => {
                return Err(Failure(
                    super::STDGEN_STATUS_INTERNAL,
                    format!(
                        "texture {index}: format {f} with colour space {c} has no Vulkan format"
                    ),
                ))
            }
        };
        let row = t.width as usize * texel as usize;
        let mut texels = Vec::with_capacity(row * t.height as usize);
        for y in 0..t.height as usize {
            // SAFETY: the view's pixels hold height rows of row_stride >= row bytes, alive while `result`.
            let src =
                unsafe { std::slice::from_raw_parts(t.pixels.add(y * t.row_stride as usize), row) };
            texels.extend_from_slice(src);
        }
        let name = format!(
            "stdgen texture {index} (layer {}, kind {})",
            t.layer, t.kind
        );
        let img = gpu.hand_out_image(&name, t.width, t.height, format, texel, &texels)?;
        let v = stdgen_vk_image {
            struct_size: 0,
            width: t.width,
            height: t.height,
            format: format.as_raw() as u32,
            image: img.image.as_raw(),
            memory: img.memory.as_raw(),
            layout: vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL.as_raw() as u32,
            reserved: 0,
        };
        // SAFETY: out holds n bytes (checked by out_size).
        unsafe { write_out(out, v, n) };
        Ok(())
    })
}
