//! Results handed to an engine as its own Vulkan objects: a `VkBuffer` or `VkImage` with a dedicated
//! `VkDeviceMemory`, filled through a staging buffer and one submission on stdgen's queue, which stdgen
//! waits for before returning. The engine owns both handles from then on (stdgen keeps no reference).

use super::conv::VkResultExt;
use super::device::{DeviceShared, Gpu};
use crate::{Error, Result};
use ash::vk;

/// A buffer and its memory, the engine's to destroy (`vkDestroyBuffer`, then `vkFreeMemory`).
#[derive(Debug, Clone, Copy)]
pub struct HandedBuffer {
    /// The buffer.
    pub buffer: vk::Buffer,
    /// Its dedicated memory (bound at offset 0).
    pub memory: vk::DeviceMemory,
    /// Size in bytes.
    pub size: u64,
}

/// An image and its memory, the engine's to destroy (`vkDestroyImage`, then `vkFreeMemory`).
#[derive(Debug, Clone, Copy)]
pub struct HandedImage {
    /// The image (2-D, one mip level, one layer, optimal tiling, in `SHADER_READ_ONLY_OPTIMAL`).
    pub image: vk::Image,
    /// Its dedicated memory (bound at offset 0).
    pub memory: vk::DeviceMemory,
}

/// Objects made while handing out, destroyed on every exit path unless `keep`-ed.
struct Scratch<'d> {
    dev: &'d ash::Device,
    buffers: Vec<vk::Buffer>,
    images: Vec<vk::Image>,
    memories: Vec<vk::DeviceMemory>,
    pool: vk::CommandPool,
    fence: vk::Fence,
    submitted: bool,
}

impl Drop for Scratch<'_> {
    fn drop(&mut self) {
        if self.fence != vk::Fence::null() {
            if self.submitted {
                // SAFETY: the fence belongs to this device and was submitted.
                let _ = unsafe { self.dev.wait_for_fences(&[self.fence], true, u64::MAX) };
            }
            // SAFETY: no pending work signals it any more.
            unsafe { self.dev.destroy_fence(self.fence, None) };
        }
        // SAFETY (below): nothing in flight uses these objects (see the fence); each was made on `dev`.
        if self.pool != vk::CommandPool::null() {
            // SAFETY: see above.
            unsafe { self.dev.destroy_command_pool(self.pool, None) };
        }
        for &b in &self.buffers {
            // SAFETY: see above.
            unsafe { self.dev.destroy_buffer(b, None) };
        }
        for &i in &self.images {
            // SAFETY: see above.
            unsafe { self.dev.destroy_image(i, None) };
        }
        for &m in &self.memories {
            // SAFETY: see above; the objects bound to it were destroyed first.
            unsafe { self.dev.free_memory(m, None) };
        }
    }
}

/// A memory type of `bits` with `want` (and, if `prefer` is given, the first one with `prefer` too).
fn memory_type(
    props: &vk::PhysicalDeviceMemoryProperties,
    bits: u32,
    want: vk::MemoryPropertyFlags,
    prefer: vk::MemoryPropertyFlags,
) -> Option<u32> {
    let ok = |i: u32, f: vk::MemoryPropertyFlags| {
        bits & (1 << i) != 0 && props.memory_types[i as usize].property_flags.contains(f)
    };
    let n = props.memory_type_count;
    (0..n)
        .find(|&i| ok(i, want | prefer))
        .or_else(|| (0..n).find(|&i| ok(i, want)))
}

impl Gpu {
    fn memory_properties(&self) -> vk::PhysicalDeviceMemoryProperties {
        let s = &self.shared;
        // SAFETY: the physical device belongs to the instance.
        unsafe {
            s.instance
                .raw
                .get_physical_device_memory_properties(s.physical)
        }
    }

    /// Allocates dedicated memory for `req` (device-local when there is such a type, else any; host-
    /// visible and coherent for staging), recorded in `scratch`.
    fn allocate(
        &self,
        scratch: &mut Scratch<'_>,
        req: vk::MemoryRequirements,
        staging: bool,
        what: &str,
    ) -> Result<vk::DeviceMemory> {
        let props = self.memory_properties();
        let (want, prefer) = if staging {
            (
                vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT,
                vk::MemoryPropertyFlags::empty(),
            )
        } else {
            (
                vk::MemoryPropertyFlags::empty(),
                vk::MemoryPropertyFlags::DEVICE_LOCAL,
            )
        };
        let ty = memory_type(&props, req.memory_type_bits, want, prefer).ok_or_else(|| {
            Error::Vulkan(format!(
                "{what}: no memory type with {want:?} among the allowed bits {:#b}",
                req.memory_type_bits
            ))
        })?;
        // SAFETY: a plain allocation of a type the requirements allow.
        let mem = unsafe {
            self.shared.raw.allocate_memory(
                &vk::MemoryAllocateInfo::default()
                    .allocation_size(req.size)
                    .memory_type_index(ty),
                None,
            )
        }
        .vk("vkAllocateMemory")?;
        scratch.memories.push(mem);
        Ok(mem)
    }

    /// A staging buffer holding `data`, recorded in `scratch`.
    fn staging(&self, scratch: &mut Scratch<'_>, data: &[u8]) -> Result<vk::Buffer> {
        let dev = &self.shared.raw;
        // SAFETY: a valid create info.
        let buf = unsafe {
            dev.create_buffer(
                &vk::BufferCreateInfo::default()
                    .size(data.len() as u64)
                    .usage(vk::BufferUsageFlags::TRANSFER_SRC)
                    .sharing_mode(vk::SharingMode::EXCLUSIVE),
                None,
            )
        }
        .vk("vkCreateBuffer (staging)")?;
        scratch.buffers.push(buf);
        // SAFETY: a buffer of this device.
        let req = unsafe { dev.get_buffer_memory_requirements(buf) };
        let mem = self.allocate(scratch, req, true, "staging buffer")?;
        // SAFETY: fresh memory of a sufficient size, bound once; mapped whole, host-coherent, written and
        // unmapped before any submission reads it.
        unsafe {
            dev.bind_buffer_memory(buf, mem, 0)
                .vk("vkBindBufferMemory (staging)")?;
            let p = dev
                .map_memory(mem, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty())
                .vk("vkMapMemory (staging)")?;
            std::ptr::copy_nonoverlapping(data.as_ptr(), p as *mut u8, data.len());
            dev.unmap_memory(mem);
        }
        Ok(buf)
    }

    /// Records `record` into a fresh command buffer, submits it on stdgen's queue (under the queue lock)
    /// and waits for it.
    fn run_once(
        &self,
        scratch: &mut Scratch<'_>,
        record: impl FnOnce(vk::CommandBuffer),
    ) -> Result<()> {
        let shared: &DeviceShared = &self.shared;
        let dev = &shared.raw;
        // SAFETY: a valid create info for stdgen's queue family.
        scratch.pool = unsafe {
            dev.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(shared.queue_family)
                    .flags(vk::CommandPoolCreateFlags::TRANSIENT),
                None,
            )
        }
        .vk("vkCreateCommandPool")?;
        // SAFETY: one primary buffer from the pool above.
        let cmd = unsafe {
            dev.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(scratch.pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            )
        }
        .vk("vkAllocateCommandBuffers")?[0];
        shared.set_name(cmd, "stdgen hand-out upload");
        // SAFETY: a fresh command buffer.
        unsafe {
            dev.begin_command_buffer(
                cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
        }
        .vk("vkBeginCommandBuffer")?;
        record(cmd);
        // SAFETY: `cmd` is recording.
        unsafe { dev.end_command_buffer(cmd) }.vk("vkEndCommandBuffer")?;
        // SAFETY: a plain fence.
        scratch.fence = unsafe { dev.create_fence(&vk::FenceCreateInfo::default(), None) }
            .vk("vkCreateFence")?;
        let cmds = [cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        shared.with_queue(|queue| {
            // SAFETY: the queue is externally synchronised (mutex and engine lock); `cmd` is executable.
            unsafe { dev.queue_submit(queue, &submit, scratch.fence) }.vk("vkQueueSubmit")
        })?;
        scratch.submitted = true;
        // SAFETY: the fence was submitted.
        unsafe { dev.wait_for_fences(&[scratch.fence], true, u64::MAX) }.vk("vkWaitForFences")?;
        Ok(())
    }

    fn scratch(&self) -> Scratch<'_> {
        Scratch {
            dev: &self.shared.raw,
            buffers: Vec::new(),
            images: Vec::new(),
            memories: Vec::new(),
            pool: vk::CommandPool::null(),
            fence: vk::Fence::null(),
            submitted: false,
        }
    }

    /// A new buffer with `usage` (plus TRANSFER_DST) holding `data`, on stdgen's queue family (exclusive),
    /// its writes made visible to every later command on that queue. `data` must not be empty.
    pub fn hand_out_buffer(
        &self,
        name: &str,
        data: &[u8],
        usage: vk::BufferUsageFlags,
    ) -> Result<HandedBuffer> {
        if data.is_empty() {
            return Err(Error::invalid(format!(
                "{name}: nothing to hand out (0 bytes)"
            )));
        }
        let dev = &self.shared.raw;
        let mut scratch = self.scratch();
        let staging = self.staging(&mut scratch, data)?;
        // SAFETY: a valid create info.
        let buffer = unsafe {
            dev.create_buffer(
                &vk::BufferCreateInfo::default()
                    .size(data.len() as u64)
                    .usage(usage | vk::BufferUsageFlags::TRANSFER_DST)
                    .sharing_mode(vk::SharingMode::EXCLUSIVE),
                None,
            )
        }
        .vk("vkCreateBuffer")?;
        scratch.buffers.push(buffer);
        self.shared.set_name(buffer, name);
        // SAFETY: a buffer of this device.
        let req = unsafe { dev.get_buffer_memory_requirements(buffer) };
        let memory = self.allocate(&mut scratch, req, false, name)?;
        // SAFETY: fresh memory of the required size, bound once.
        unsafe { dev.bind_buffer_memory(buffer, memory, 0) }.vk("vkBindBufferMemory")?;
        let size = data.len() as u64;
        self.run_once(&mut scratch, |cmd| {
            let region = [vk::BufferCopy {
                src_offset: 0,
                dst_offset: 0,
                size,
            }];
            let barrier = [vk::BufferMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .dst_access_mask(vk::AccessFlags::MEMORY_READ | vk::AccessFlags::MEMORY_WRITE)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .buffer(buffer)
                .offset(0)
                .size(vk::WHOLE_SIZE)];
            // SAFETY: `cmd` is recording; both buffers are live and `size` bytes long.
            unsafe {
                dev.cmd_copy_buffer(cmd, staging, buffer, &region);
                dev.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::PipelineStageFlags::ALL_COMMANDS,
                    vk::DependencyFlags::empty(),
                    &[],
                    &barrier,
                    &[],
                );
            }
        })?;
        // Handed out: the engine owns buffer and memory now.
        scratch.buffers.retain(|&b| b != buffer);
        scratch.memories.retain(|&m| m != memory);
        Ok(HandedBuffer {
            buffer,
            memory,
            size,
        })
    }

    /// A new 2-D image of `format` (SAMPLED | TRANSFER_SRC | TRANSFER_DST, optimal tiling, exclusive to
    /// stdgen's queue family) holding `texels` (`height` rows of `width * texel_bytes`, tightly packed), in
    /// `SHADER_READ_ONLY_OPTIMAL` with its writes visible to every later command on that queue.
    pub fn hand_out_image(
        &self,
        name: &str,
        width: u32,
        height: u32,
        format: vk::Format,
        texel_bytes: u32,
        texels: &[u8],
    ) -> Result<HandedImage> {
        let expected = width as u64 * height as u64 * texel_bytes as u64;
        if width == 0 || height == 0 || texels.len() as u64 != expected {
            return Err(Error::invalid(format!(
                "{name}: {width} x {height} texels of {texel_bytes} bytes need {expected} bytes, the texture has {}",
                texels.len()
            )));
        }
        let s = &self.shared;
        // SAFETY: the physical device belongs to the instance.
        let fp = unsafe {
            s.instance
                .raw
                .get_physical_device_format_properties(s.physical, format)
        };
        let need = vk::FormatFeatureFlags::SAMPLED_IMAGE
            | vk::FormatFeatureFlags::TRANSFER_SRC
            | vk::FormatFeatureFlags::TRANSFER_DST;
        if !fp.optimal_tiling_features.contains(need) {
            return Err(Error::invalid(format!(
                "{name}: the device cannot sample or copy {format:?} images with optimal tiling (has {:?})",
                fp.optimal_tiling_features
            )));
        }
        // SAFETY: as above.
        let props = unsafe { s.instance.raw.get_physical_device_properties(s.physical) };
        let max = props.limits.max_image_dimension2_d;
        if width > max || height > max {
            return Err(Error::OverBudget(format!(
                "{name}: {width} x {height} exceeds the device's maxImageDimension2D {max}"
            )));
        }
        let dev = &s.raw;
        let mut scratch = self.scratch();
        let staging = self.staging(&mut scratch, texels)?;
        // SAFETY: a valid create info (format support and size checked above).
        let image = unsafe {
            dev.create_image(
                &vk::ImageCreateInfo::default()
                    .image_type(vk::ImageType::TYPE_2D)
                    .format(format)
                    .extent(vk::Extent3D {
                        width,
                        height,
                        depth: 1,
                    })
                    .mip_levels(1)
                    .array_layers(1)
                    .samples(vk::SampleCountFlags::TYPE_1)
                    .tiling(vk::ImageTiling::OPTIMAL)
                    .usage(
                        vk::ImageUsageFlags::SAMPLED
                            | vk::ImageUsageFlags::TRANSFER_SRC
                            | vk::ImageUsageFlags::TRANSFER_DST,
                    )
                    .sharing_mode(vk::SharingMode::EXCLUSIVE)
                    .initial_layout(vk::ImageLayout::UNDEFINED),
                None,
            )
        }
        .vk("vkCreateImage")?;
        scratch.images.push(image);
        s.set_name(image, name);
        // SAFETY: an image of this device.
        let req = unsafe { dev.get_image_memory_requirements(image) };
        let memory = self.allocate(&mut scratch, req, false, name)?;
        // SAFETY: fresh memory of the required size, bound once.
        unsafe { dev.bind_image_memory(image, memory, 0) }.vk("vkBindImageMemory")?;
        let range = vk::ImageSubresourceRange {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            base_mip_level: 0,
            level_count: 1,
            base_array_layer: 0,
            layer_count: 1,
        };
        self.run_once(&mut scratch, |cmd| {
            let to_dst = [vk::ImageMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::empty())
                .dst_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .old_layout(vk::ImageLayout::UNDEFINED)
                .new_layout(vk::ImageLayout::TRANSFER_DST_OPTIMAL)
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
                    width,
                    height,
                    depth: 1,
                },
            }];
            let to_read = [vk::ImageMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .dst_access_mask(vk::AccessFlags::MEMORY_READ)
                .old_layout(vk::ImageLayout::TRANSFER_DST_OPTIMAL)
                .new_layout(vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(range)];
            // SAFETY: `cmd` is recording; the image is live, the copy covers it exactly from the staging
            // buffer of `expected` bytes, and the layouts chain UNDEFINED -> TRANSFER_DST -> SHADER_READ.
            unsafe {
                dev.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::TOP_OF_PIPE,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::DependencyFlags::empty(),
                    &[],
                    &[],
                    &to_dst,
                );
                dev.cmd_copy_buffer_to_image(
                    cmd,
                    staging,
                    image,
                    vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                    &region,
                );
                dev.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::PipelineStageFlags::ALL_COMMANDS,
                    vk::DependencyFlags::empty(),
                    &[],
                    &[],
                    &to_read,
                );
            }
        })?;
        scratch.images.retain(|&i| i != image);
        scratch.memories.retain(|&m| m != memory);
        Ok(HandedImage { image, memory })
    }
}
