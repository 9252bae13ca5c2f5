//! GPU work recorded as data: a list of dispatches, fills and copies that becomes one submission with a
//! barrier between steps and a timestamp after each dispatch.

use super::buffer::{Buffer, BufferSlice};
use super::conv::VkResultExt;
use super::device::Gpu;
use super::pipeline::{KernelDef, Pipeline};
use crate::{Error, Result};
use ash::vk;
use std::sync::Arc;

enum Op {
    Dispatch {
        pipeline: Arc<Pipeline>,
        bindings: Vec<(u32, vk::Buffer, u64, u64)>,
        push: Vec<u8>,
        groups: [u32; 3],
        /// Floating-point operations the recording code declared ([`Recorder::count_flops`]).
        flops: u64,
    },
    Fill {
        buffer: vk::Buffer,
        offset: u64,
        size: u64,
        value: u32,
    },
    Copy {
        src: vk::Buffer,
        dst: vk::Buffer,
        region: vk::BufferCopy,
    },
}

/// GPU time per kernel, accumulated over a submission (or several, with [`Timings::merge`]).
#[derive(Debug, Clone, Default)]
pub struct Timings {
    /// (kernel name, dispatches, nanoseconds), in first-seen order.
    pub kernels: Vec<(&'static str, u32, u64)>,
    /// (kernel name, floating-point operations) for kernels whose recorders declared them (matmul,
    /// attention), in first-seen order.
    pub flops: Vec<(&'static str, u64)>,
    /// Sum of all dispatch times (nanoseconds).
    pub total_ns: u64,
    /// Dispatches recorded.
    pub dispatches: u32,
    /// Submissions.
    pub submissions: u32,
}

impl Timings {
    fn add(&mut self, name: &'static str, ns: u64, flops: u64) {
        if flops > 0 {
            match self.flops.iter_mut().find(|k| k.0 == name) {
                Some(k) => k.1 += flops,
                None => self.flops.push((name, flops)),
            }
        }
        self.total_ns += ns;
        match self.kernels.iter_mut().find(|k| k.0 == name) {
            Some(k) => {
                k.1 += 1;
                k.2 += ns;
            }
            None => self.kernels.push((name, 1, ns)),
        }
    }

    /// Achieved GFLOP/s over the kernels whose names start with `prefix` and declared their operations
    /// (None without timestamps or declared operations).
    pub fn gflops(&self, prefix: &str) -> Option<f64> {
        let flops: u64 = self
            .flops
            .iter()
            .filter(|k| k.0.starts_with(prefix))
            .map(|k| k.1)
            .sum();
        let ns: u64 = self
            .kernels
            .iter()
            .filter(|k| k.0.starts_with(prefix) && self.flops.iter().any(|f| f.0 == k.0))
            .map(|k| k.2)
            .sum();
        (flops > 0 && ns > 0).then(|| flops as f64 / ns as f64)
    }

    /// Adds `other` into `self`.
    pub fn merge(&mut self, other: &Timings) {
        for &(name, n, ns) in &other.kernels {
            match self.kernels.iter_mut().find(|k| k.0 == name) {
                Some(k) => {
                    k.1 += n;
                    k.2 += ns;
                }
                None => self.kernels.push((name, n, ns)),
            }
        }
        for &(name, f) in &other.flops {
            match self.flops.iter_mut().find(|k| k.0 == name) {
                Some(k) => k.1 += f,
                None => self.flops.push((name, f)),
            }
        }
        self.total_ns += other.total_ns;
        self.dispatches += other.dispatches;
        self.submissions += other.submissions;
    }
}

/// Records GPU work; nothing runs until [`Recorder::submit`]. Bound buffers must outlive the recorder.
pub struct Recorder<'a> {
    gpu: &'a Gpu,
    ops: Vec<Op>,
    label: &'static str,
    _buffers: std::marker::PhantomData<&'a Buffer>,
}

impl Gpu {
    /// Starts recording a submission named `label` (its command buffer's debug name).
    pub fn record(&self, label: &'static str) -> Recorder<'_> {
        Recorder {
            gpu: self,
            ops: Vec::new(),
            label,
            _buffers: std::marker::PhantomData,
        }
    }

    /// Copies `size` bytes between buffers and waits.
    pub(crate) fn copy_now(
        &self,
        src: &Buffer,
        src_off: u64,
        dst: &Buffer,
        dst_off: u64,
        size: u64,
    ) -> Result<()> {
        let mut r = self.record("copy");
        r.ops.push(Op::Copy {
            src: src.raw,
            dst: dst.raw,
            region: vk::BufferCopy {
                src_offset: src_off,
                dst_offset: dst_off,
                size,
            },
        });
        r.submit().map(|_| ())
    }
}

impl<'a> Recorder<'a> {
    /// The device this recorder submits to.
    pub fn gpu(&self) -> &'a Gpu {
        self.gpu
    }

    /// Number of recorded steps.
    pub fn len(&self) -> usize {
        self.ops.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }

    /// Records `kernel` over `invocations` threads (1-D; spread over a 2-D grid of workgroups when the count
    /// exceeds the device's per-dimension limit: kernels index with `gid.x + gid.y * nwg.x * wg_x`).
    pub fn dispatch<P: bytemuck::Pod>(
        &mut self,
        kernel: &KernelDef,
        bindings: &[BufferSlice<'a>],
        params: &P,
        invocations: u64,
    ) -> Result<()> {
        let wg = kernel.workgroup_size[0] as u64;
        let groups = invocations.div_ceil(wg);
        let max = self.gpu.info().limits.max_compute_work_group_count;
        let (gx, gy) = if groups <= max[0] as u64 {
            (groups as u32, 1u32)
        } else {
            let gx = max[0] as u64;
            let gy = groups.div_ceil(gx);
            if gy > max[1] as u64 {
                return Err(Error::OverBudget(format!(
                    "kernel {} over {invocations} invocations exceeds the device's dispatch limits {max:?}",
                    kernel.name
                )));
            }
            (gx as u32, gy as u32)
        };
        self.dispatch_groups(kernel, bindings, params, [gx, gy, 1])
    }

    /// Records `kernel` with an explicit workgroup count.
    pub fn dispatch_groups<P: bytemuck::Pod>(
        &mut self,
        kernel: &KernelDef,
        bindings: &[BufferSlice<'a>],
        params: &P,
        groups: [u32; 3],
    ) -> Result<()> {
        if groups.contains(&0) {
            return Ok(());
        }
        let push: Vec<u8> = bytemuck::bytes_of(params).to_vec();
        if push.len() != kernel.params_size {
            return Err(Error::internal(format!(
                "kernel {}: parameters are {} bytes, the WGSL block is {}",
                kernel.name,
                push.len(),
                kernel.params_size
            )));
        }
        if bindings.len() != kernel.bindings.len() {
            return Err(Error::internal(format!(
                "kernel {}: {} buffers bound, the kernel uses {}",
                kernel.name,
                bindings.len(),
                kernel.bindings.len()
            )));
        }
        let limits = &self.gpu.info().limits;
        let mut b = Vec::with_capacity(bindings.len());
        for (slice, &(binding, _)) in bindings.iter().zip(kernel.bindings) {
            if slice.size > self.gpu.max_binding_bytes() {
                return Err(Error::OverBudget(format!(
                    "kernel {} binding {binding} ('{}') covers {} bytes; the device binds at most {}",
                    kernel.name,
                    slice.buffer.name(),
                    slice.size,
                    self.gpu.max_binding_bytes()
                )));
            }
            if slice.offset % limits.min_storage_buffer_offset_alignment.max(1) != 0 {
                return Err(Error::internal(format!(
                    "kernel {} binding {binding}: offset {} not aligned to {}",
                    kernel.name, slice.offset, limits.min_storage_buffer_offset_alignment
                )));
            }
            b.push((binding, slice.buffer.raw, slice.offset, slice.size));
        }
        let pipeline = self.gpu.pipeline(kernel)?;
        self.ops.push(Op::Dispatch {
            pipeline,
            bindings: b,
            push,
            groups,
            flops: 0,
        });
        Ok(())
    }

    /// Declares the floating-point operations of the last recorded dispatch, so [`Timings`] can report
    /// achieved GFLOP/s per kernel. Does nothing if the last operation is not a dispatch.
    pub fn count_flops(&mut self, flops: u64) {
        if let Some(Op::Dispatch { flops: f, .. }) = self.ops.last_mut() {
            *f += flops;
        }
    }

    /// Fills a buffer with a repeated 32-bit word.
    pub fn fill(&mut self, buffer: &'a Buffer, value: u32) {
        self.ops.push(Op::Fill {
            buffer: buffer.raw,
            offset: 0,
            size: vk::WHOLE_SIZE,
            value,
        });
    }

    /// Copies `size` bytes from `src` to `dst`.
    pub fn copy(
        &mut self,
        src: &'a Buffer,
        src_offset: u64,
        dst: &'a Buffer,
        dst_offset: u64,
        size: u64,
    ) -> Result<()> {
        if src_offset + size > src.size() || dst_offset + size > dst.size() {
            return Err(Error::internal(format!(
                "copy of {size} bytes out of range ({} -> {})",
                src.name(),
                dst.name()
            )));
        }
        if size > 0 {
            self.ops.push(Op::Copy {
                src: src.raw,
                dst: dst.raw,
                region: vk::BufferCopy {
                    src_offset,
                    dst_offset,
                    size,
                },
            });
        }
        Ok(())
    }

    /// Runs everything recorded as one submission and waits for it; returns the GPU time per kernel.
    pub fn submit(self) -> Result<Timings> {
        let mut timings = Timings::default();
        if self.ops.is_empty() {
            return Ok(timings);
        }
        let shared = &self.gpu.shared;
        let dev = &shared.raw;
        let n_dispatch = self
            .ops
            .iter()
            .filter(|o| matches!(o, Op::Dispatch { .. }))
            .count() as u32;
        let n_desc: u32 = self
            .ops
            .iter()
            .map(|o| {
                if let Op::Dispatch { bindings, .. } = o {
                    bindings.len() as u32
                } else {
                    0
                }
            })
            .sum();
        let mut res = Resources {
            dev,
            pool: vk::CommandPool::null(),
            desc_pool: vk::DescriptorPool::null(),
            query: vk::QueryPool::null(),
            fence: vk::Fence::null(),
            submitted: false,
        };

        // Every object below is created on `dev` and owned by `res`, which destroys it on every exit path,
        // after waiting for the fence if the work was submitted.
        // SAFETY: a valid create info for a queue family of this device.
        res.pool = unsafe {
            dev.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(shared.queue_family)
                    .flags(vk::CommandPoolCreateFlags::TRANSIENT),
                None,
            )
        }
        .vk("vkCreateCommandPool")?;
        shared.set_name(res.pool, self.label);
        if n_dispatch > 0 {
            let sizes = [vk::DescriptorPoolSize {
                ty: vk::DescriptorType::STORAGE_BUFFER,
                descriptor_count: n_desc.max(1),
            }];
            // SAFETY: one set per dispatch, one descriptor per binding: what the loop below allocates.
            res.desc_pool = unsafe {
                dev.create_descriptor_pool(
                    &vk::DescriptorPoolCreateInfo::default()
                        .max_sets(n_dispatch)
                        .pool_sizes(&sizes),
                    None,
                )
            }
            .vk("vkCreateDescriptorPool")?;
            shared.set_name(res.desc_pool, self.label);
        }
        let timestamps = shared.timestamps && n_dispatch > 0;
        if timestamps {
            // SAFETY: the queue family supports timestamps (checked when the device was opened).
            res.query = unsafe {
                dev.create_query_pool(
                    &vk::QueryPoolCreateInfo::default()
                        .query_type(vk::QueryType::TIMESTAMP)
                        .query_count(n_dispatch + 1),
                    None,
                )
            }
            .vk("vkCreateQueryPool")?;
            shared.set_name(res.query, self.label);
        }
        // SAFETY: one primary buffer from the pool created above.
        let cmd = unsafe {
            dev.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(res.pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            )
        }
        .vk("vkAllocateCommandBuffers")?[0];
        shared.set_name(cmd, self.label);
        // SAFETY: a freshly allocated command buffer in the initial state.
        unsafe {
            dev.begin_command_buffer(
                cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
        }
        .vk("vkBeginCommandBuffer")?;
        if timestamps {
            // SAFETY: `cmd` is recording; the pool holds n_dispatch + 1 queries, reset before first use.
            unsafe {
                dev.cmd_reset_query_pool(cmd, res.query, 0, n_dispatch + 1);
                dev.cmd_write_timestamp(cmd, vk::PipelineStageFlags::TOP_OF_PIPE, res.query, 0);
            }
        }
        // Every step depends on the one before: a full memory barrier between steps keeps the recorded
        // order the execution order (the graphs here are chains; finer barriers have not paid off yet).
        let barrier = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(
                vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_READ
                    | vk::AccessFlags::TRANSFER_WRITE,
            )];
        let stages = vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER;
        let mut names = Vec::with_capacity(n_dispatch as usize);
        let mut qi = 1u32;
        for (i, op) in self.ops.iter().enumerate() {
            if i > 0 {
                // SAFETY: `cmd` is recording; a global memory barrier between compute/transfer stages.
                unsafe {
                    dev.cmd_pipeline_barrier(
                        cmd,
                        stages,
                        stages,
                        vk::DependencyFlags::empty(),
                        &barrier,
                        &[],
                        &[],
                    )
                };
            }
            match op {
                Op::Dispatch {
                    pipeline,
                    bindings,
                    push,
                    groups,
                    flops,
                } => {
                    let layouts = [pipeline.set_layout];
                    // SAFETY: the pool was sized for one set per dispatch; the layout is the pipeline's.
                    let set = unsafe {
                        dev.allocate_descriptor_sets(
                            &vk::DescriptorSetAllocateInfo::default()
                                .descriptor_pool(res.desc_pool)
                                .set_layouts(&layouts),
                        )
                    }
                    .vk("vkAllocateDescriptorSets")?[0];
                    shared.set_name(set, pipeline.def.name);
                    let infos: Vec<[vk::DescriptorBufferInfo; 1]> = bindings
                        .iter()
                        .map(|&(_, buf, off, size)| {
                            [vk::DescriptorBufferInfo {
                                buffer: buf,
                                offset: off,
                                range: size,
                            }]
                        })
                        .collect();
                    let writes: Vec<vk::WriteDescriptorSet> = bindings
                        .iter()
                        .zip(&infos)
                        .map(|(&(binding, ..), info)| {
                            vk::WriteDescriptorSet::default()
                                .dst_set(set)
                                .dst_binding(binding)
                                .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                                .buffer_info(info)
                        })
                        .collect();
                    // SAFETY: the set is not in use; each binding is a storage buffer of the layout, and the
                    // ranges were checked against the buffers and the device's limits when recorded.
                    unsafe { dev.update_descriptor_sets(&writes, &[]) };
                    // SAFETY: `cmd` is recording; pipeline, layout and set belong to this device, the push
                    // constants match the layout's range (checked when recorded), and the buffers outlive
                    // the submission (the recorder borrows them).
                    unsafe {
                        dev.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipeline.raw);
                        dev.cmd_bind_descriptor_sets(
                            cmd,
                            vk::PipelineBindPoint::COMPUTE,
                            pipeline.layout,
                            0,
                            &[set],
                            &[],
                        );
                        if !push.is_empty() {
                            dev.cmd_push_constants(
                                cmd,
                                pipeline.layout,
                                vk::ShaderStageFlags::COMPUTE,
                                0,
                                push,
                            );
                        }
                        dev.cmd_dispatch(cmd, groups[0], groups[1], groups[2]);
                    }
                    if timestamps {
                        // SAFETY: query `qi` <= n_dispatch lies in the pool and was reset above.
                        unsafe {
                            dev.cmd_write_timestamp(
                                cmd,
                                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                                res.query,
                                qi,
                            )
                        };
                    }
                    qi += 1;
                    names.push((pipeline.def.name, *flops));
                }
                Op::Fill {
                    buffer,
                    offset,
                    size,
                    value,
                } => {
                    // SAFETY: `cmd` is recording; the buffer outlives the submission, the range is whole.
                    unsafe { dev.cmd_fill_buffer(cmd, *buffer, *offset, *size, *value) }
                }
                Op::Copy { src, dst, region } => {
                    // SAFETY: `cmd` is recording; the region was checked against both buffers.
                    unsafe { dev.cmd_copy_buffer(cmd, *src, *dst, std::slice::from_ref(region)) }
                }
            }
        }
        // SAFETY: `cmd` is recording.
        unsafe { dev.end_command_buffer(cmd) }.vk("vkEndCommandBuffer")?;
        // SAFETY: a plain fence create info.
        res.fence = unsafe { dev.create_fence(&vk::FenceCreateInfo::default(), None) }
            .vk("vkCreateFence")?;
        let cmds = [cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        shared.with_queue(|queue| {
            // SAFETY: the queue is externally synchronised (stdgen's mutex and the engine's queue lock);
            // `cmd` is executable and the fence unsignalled.
            unsafe { dev.queue_submit(queue, &submit, res.fence) }.vk("vkQueueSubmit")
        })?;
        res.submitted = true;
        // The fence wait does not use the queue, so it runs without the queue lock (an engine's frame is
        // not held up for the length of stdgen's work).
        // SAFETY: the fence was submitted above.
        unsafe { dev.wait_for_fences(&[res.fence], true, u64::MAX) }.vk("vkWaitForFences")?;
        timings.dispatches = n_dispatch;
        timings.submissions = 1;
        if timestamps {
            let mut stamps = vec![0u64; n_dispatch as usize + 1];
            // SAFETY: the submission finished (fence waited); the slice holds every query of the pool.
            unsafe {
                dev.get_query_pool_results(
                    res.query,
                    0,
                    &mut stamps,
                    vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
                )
            }
            .vk("vkGetQueryPoolResults")?;
            let period = shared.info.limits.timestamp_period_ns as f64;
            for (i, &(name, flops)) in names.iter().enumerate() {
                let ticks = stamps[i + 1].saturating_sub(stamps[i]);
                timings.add(name, (ticks as f64 * period) as u64, flops);
            }
        } else {
            for &(name, flops) in &names {
                timings.add(name, 0, flops);
            }
        }
        Ok(timings)
    }
}

/// Per-submission objects, destroyed however `submit` exits.
struct Resources<'d> {
    dev: &'d ash::Device,
    pool: vk::CommandPool,
    desc_pool: vk::DescriptorPool,
    query: vk::QueryPool,
    fence: vk::Fence,
    submitted: bool,
}

impl Drop for Resources<'_> {
    fn drop(&mut self) {
        if self.fence != vk::Fence::null() {
            // If we bail out between submit and wait, wait now rather than free objects in flight.
            if self.submitted {
                // SAFETY: the fence belongs to this device and was submitted.
                let _ = unsafe { self.dev.wait_for_fences(&[self.fence], true, u64::MAX) };
            }
            // SAFETY: the work that signals it is done (waited above, or never submitted).
            unsafe { self.dev.destroy_fence(self.fence, None) };
        }
        // SAFETY (for the three below): no submission using them is in flight any more (see the fence).
        if self.query != vk::QueryPool::null() {
            // SAFETY: see above.
            unsafe { self.dev.destroy_query_pool(self.query, None) };
        }
        if self.desc_pool != vk::DescriptorPool::null() {
            // SAFETY: see above; destroying the pool frees its sets.
            unsafe { self.dev.destroy_descriptor_pool(self.desc_pool, None) };
        }
        if self.pool != vk::CommandPool::null() {
            // SAFETY: see above; destroying the pool frees its command buffer.
            unsafe { self.dev.destroy_command_pool(self.pool, None) };
        }
    }
}
