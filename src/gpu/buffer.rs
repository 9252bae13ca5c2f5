//! Storage buffers with upload/download, allocated through gpu-allocator, and per-call memory budgets.

use super::conv::VkResultExt;
use super::device::{DeviceShared, Gpu};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// A device-memory budget for one piece of work (one `generate` call): allocations beyond it fail with
/// [`Error::OverBudget`] before touching the driver.
#[derive(Debug)]
pub struct Budget {
    limit: u64,
    used: AtomicU64,
    peak: AtomicU64,
}

impl Budget {
    /// A budget of `limit` bytes (`u64::MAX`: unlimited).
    pub fn new(limit: u64) -> Arc<Budget> {
        Arc::new(Budget {
            limit,
            used: AtomicU64::new(0),
            peak: AtomicU64::new(0),
        })
    }

    /// The limit in bytes.
    pub fn limit(&self) -> u64 {
        self.limit
    }

    /// Bytes held now.
    pub fn used(&self) -> u64 {
        self.used.load(Ordering::Relaxed)
    }

    /// Highest `used` so far.
    pub fn peak(&self) -> u64 {
        self.peak.load(Ordering::Relaxed)
    }

    fn reserve(&self, name: &str, bytes: u64) -> Result<()> {
        let mut cur = self.used.load(Ordering::Relaxed);
        loop {
            let next = cur.saturating_add(bytes);
            if next > self.limit {
                return Err(Error::OverBudget(format!(
                    "buffer '{name}' of {bytes} bytes would bring device memory to {next} bytes, over the budget of {} bytes",
                    self.limit
                )));
            }
            match self
                .used
                .compare_exchange_weak(cur, next, Ordering::Relaxed, Ordering::Relaxed)
            {
                Ok(_) => {
                    self.peak.fetch_max(next, Ordering::Relaxed);
                    return Ok(());
                }
                Err(c) => cur = c,
            }
        }
    }

    fn release(&self, bytes: u64) {
        self.used.fetch_sub(bytes, Ordering::Relaxed);
    }
}

/// How the elements of a buffer are stored, so a kernel reading it as a matmul or conv2d weight knows how to
/// unpack it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DType {
    /// One IEEE float32 per 4 bytes.
    #[default]
    F32,
    /// Two IEEE float16 per u32, the element with the lower index in the low half (little-endian order);
    /// an odd count leaves the last high half as padding.
    F16,
}

impl DType {
    /// Bytes `count` elements occupy (f16 padded to whole u32 words).
    pub fn bytes(self, count: usize) -> u64 {
        match self {
            DType::F32 => count as u64 * 4,
            DType::F16 => count.div_ceil(2) as u64 * 4,
        }
    }
}

/// A storage buffer in device memory. Freed on drop.
pub struct Buffer {
    pub(crate) shared: Arc<DeviceShared>,
    pub(crate) raw: vk::Buffer,
    allocation: Option<Allocation>,
    size: u64,
    name: String,
    budget: Option<Arc<Budget>>,
    dtype: DType,
}

impl std::fmt::Debug for Buffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Buffer('{}', {} bytes, {:?})",
            self.name, self.size, self.dtype
        )
    }
}

/// A byte range of a buffer, as bound to a kernel.
#[derive(Debug, Clone, Copy)]
pub struct BufferSlice<'a> {
    pub(crate) buffer: &'a Buffer,
    pub(crate) offset: u64,
    pub(crate) size: u64,
}

impl Buffer {
    /// Size in bytes.
    pub fn size(&self) -> u64 {
        self.size
    }

    /// Debug name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// How the elements are stored ([`DType::F32`] unless the buffer was made by
    /// [`Tensor::from_slice_f16`](super::Tensor::from_slice_f16) or
    /// [`Tensor::from_f16_bits`](super::Tensor::from_f16_bits)).
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    pub(crate) fn set_dtype(&mut self, dtype: DType) {
        self.dtype = dtype;
    }

    /// Whether the buffer belongs to `gpu`'s device.
    pub fn is_on(&self, gpu: &Gpu) -> bool {
        Arc::ptr_eq(&self.shared, &gpu.shared)
    }

    /// The whole buffer as a binding.
    pub fn all(&self) -> BufferSlice<'_> {
        BufferSlice {
            buffer: self,
            offset: 0,
            size: self.size,
        }
    }

    /// `size` bytes from `offset` as a binding.
    pub fn slice(&self, offset: u64, size: u64) -> Result<BufferSlice<'_>> {
        if offset.checked_add(size).is_none_or(|end| end > self.size) {
            return Err(Error::internal(format!(
                "slice {offset}+{size} outside buffer '{}' of {} bytes",
                self.name, self.size
            )));
        }
        Ok(BufferSlice {
            buffer: self,
            offset,
            size,
        })
    }

    fn mapped(&self) -> Option<*mut u8> {
        self.allocation
            .as_ref()
            .and_then(|a| a.mapped_ptr())
            .map(|p| p.as_ptr() as *mut u8)
    }

    /// Writes `data` at byte `offset`.
    pub fn write<T: bytemuck::Pod>(&self, offset: u64, data: &[T]) -> Result<()> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        self.check_range(offset, bytes.len() as u64)?;
        if bytes.is_empty() {
            return Ok(());
        }
        if let Some(ptr) = self.mapped() {
            // SAFETY: the range was checked against the buffer size; the mapping is host-coherent memory owned
            // by this buffer; no GPU work on it is in flight (submissions wait before returning).
            unsafe {
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), ptr.add(offset as usize), bytes.len())
            };
            return Ok(());
        }
        let gpu = Gpu {
            shared: self.shared.clone(),
        };
        let staging = gpu.create_buffer(
            "staging upload",
            bytes.len() as u64,
            MemoryLocation::CpuToGpu,
            None,
        )?;
        staging.write(0, bytes)?;
        gpu.copy_now(&staging, 0, self, offset, bytes.len() as u64)
    }

    /// Reads `count` values of `T` from byte `offset`.
    pub fn read<T: bytemuck::Pod>(&self, offset: u64, count: usize) -> Result<Vec<T>> {
        let n = (count * std::mem::size_of::<T>()) as u64;
        self.check_range(offset, n)?;
        let mut out = vec![T::zeroed(); count];
        if n == 0 {
            return Ok(out);
        }
        if let Some(ptr) = self.mapped() {
            let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut out);
            // SAFETY: range checked; no GPU work on this buffer is in flight.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    ptr.add(offset as usize),
                    dst.as_mut_ptr(),
                    n as usize,
                )
            };
            return Ok(out);
        }
        let gpu = Gpu {
            shared: self.shared.clone(),
        };
        let staging = gpu.create_buffer("staging download", n, MemoryLocation::GpuToCpu, None)?;
        gpu.copy_now(self, offset, &staging, 0, n)?;
        staging.read(0, count)
    }

    fn check_range(&self, offset: u64, len: u64) -> Result<()> {
        if offset.checked_add(len).is_none_or(|e| e > self.size) {
            return Err(Error::internal(format!(
                "access {offset}+{len} outside buffer '{}' of {} bytes",
                self.name, self.size
            )));
        }
        Ok(())
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        // SAFETY: submissions wait for completion, so no GPU work uses this buffer any more.
        unsafe { self.shared.raw.destroy_buffer(self.raw, None) };
        if let Some(a) = self.allocation.take() {
            if let Some(alloc) = self.shared.allocator.lock().as_mut() {
                let _ = alloc.free(a);
            }
        }
        self.shared.memory.sub(self.size);
        if let Some(b) = &self.budget {
            b.release(self.size);
        }
    }
}

impl Gpu {
    /// A device-local storage buffer of `bytes` (rounded up to 16), contents undefined.
    pub fn buffer(&self, name: &str, bytes: u64) -> Result<Buffer> {
        self.create_buffer(name, bytes, MemoryLocation::GpuOnly, None)
    }

    /// Like [`Gpu::buffer`], counted against `budget`.
    pub fn buffer_in(&self, budget: &Arc<Budget>, name: &str, bytes: u64) -> Result<Buffer> {
        self.create_buffer(name, bytes, MemoryLocation::GpuOnly, Some(budget))
    }

    /// A buffer holding `data`.
    pub fn buffer_from<T: bytemuck::Pod>(&self, name: &str, data: &[T]) -> Result<Buffer> {
        let b = self.buffer(name, std::mem::size_of_val(data) as u64)?;
        b.write(0, data)?;
        Ok(b)
    }

    /// Like [`Gpu::buffer_from`], counted against `budget`.
    pub fn buffer_from_in<T: bytemuck::Pod>(
        &self,
        budget: &Arc<Budget>,
        name: &str,
        data: &[T],
    ) -> Result<Buffer> {
        let b = self.buffer_in(budget, name, std::mem::size_of_val(data) as u64)?;
        b.write(0, data)?;
        Ok(b)
    }

    pub(crate) fn create_buffer(
        &self,
        name: &str,
        bytes: u64,
        location: MemoryLocation,
        budget: Option<&Arc<Budget>>,
    ) -> Result<Buffer> {
        let size = bytes.max(16).div_ceil(16) * 16;
        let max = self.shared.info.limits.max_memory_allocation_size;
        if max > 0 && size > max {
            return Err(Error::OverBudget(format!(
                "buffer '{name}' needs {size} bytes, more than the device's largest allocation ({max} bytes)"
            )));
        }
        if let Some(b) = budget {
            b.reserve(name, size)?;
        }
        let release = |_: &Error| {
            if let Some(b) = budget {
                b.release(size);
            }
        };
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(
                vk::BufferUsageFlags::STORAGE_BUFFER
                    | vk::BufferUsageFlags::TRANSFER_SRC
                    | vk::BufferUsageFlags::TRANSFER_DST,
            )
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        let dev = &self.shared.raw;
        // SAFETY: valid create info.
        let raw = unsafe { dev.create_buffer(&info, None) }
            .vk("vkCreateBuffer")
            .inspect_err(release)?;
        // SAFETY: `raw` is a valid buffer of this device.
        let requirements = unsafe { dev.get_buffer_memory_requirements(raw) };
        let allocation = {
            let mut guard = self.shared.allocator.lock();
            let alloc = guard
                .as_mut()
                .ok_or_else(|| Error::internal("allocator already destroyed"));
            alloc.and_then(|a| {
                a.allocate(&AllocationCreateDesc {
                    name,
                    requirements,
                    location,
                    linear: true,
                    allocation_scheme: AllocationScheme::GpuAllocatorManaged,
                })
                .map_err(|e| {
                    Error::OutOfMemory(format!("allocating {size} bytes for buffer '{name}': {e}"))
                })
            })
        };
        let allocation = match allocation {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: the buffer was never bound or used.
                unsafe { dev.destroy_buffer(raw, None) };
                release(&e);
                return Err(e);
            }
        };
        // SAFETY: memory from the allocator satisfies `requirements`; offset is its sub-allocation offset.
        let bound =
            unsafe { dev.bind_buffer_memory(raw, allocation.memory(), allocation.offset()) };
        if let Err(e) = bound {
            // SAFETY: binding failed, so the buffer was never bound or used.
            unsafe { dev.destroy_buffer(raw, None) };
            if let Some(a) = self.shared.allocator.lock().as_mut() {
                let _ = a.free(allocation);
            }
            let e = super::conv::map_err("vkBindBufferMemory", e);
            release(&e);
            return Err(e);
        }
        self.shared.set_name(raw, name);
        self.shared.memory.add(size);
        Ok(Buffer {
            shared: self.shared.clone(),
            raw,
            allocation: Some(allocation),
            size,
            name: name.to_string(),
            budget: budget.cloned(),
            dtype: DType::F32,
        })
    }
}
