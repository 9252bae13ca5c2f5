//! Float32 tensors on the GPU: a buffer and a row-major shape. Ops (in `kernels/`) record into a
//! [`Recorder`](crate::gpu::Recorder) and never allocate; callers allocate outputs up front.

use super::buffer::{Budget, Buffer};
use super::device::Gpu;
use crate::{Error, Result};
use std::sync::Arc;

/// A contiguous row-major float32 tensor in device memory.
pub struct Tensor {
    /// The storage (at least `numel * 4` bytes).
    pub buf: Buffer,
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor('{}', {:?})", self.buf.name(), self.shape)
    }
}

impl Tensor {
    /// An uninitialised tensor.
    pub fn new(gpu: &Gpu, budget: &Arc<Budget>, name: &str, shape: &[usize]) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        Ok(Tensor {
            buf: gpu.buffer_in(budget, name, (n.max(1) * 4) as u64)?,
            shape: shape.to_vec(),
        })
    }

    /// A tensor holding `data` (length must equal the shape's element count).
    pub fn from_slice(
        gpu: &Gpu,
        budget: &Arc<Budget>,
        name: &str,
        shape: &[usize],
        data: &[f32],
    ) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::internal(format!(
                "tensor '{name}': shape {shape:?} needs {n} values, got {}",
                data.len()
            )));
        }
        let t = Tensor::new(gpu, budget, name, shape)?;
        t.buf.write(0, data)?;
        Ok(t)
    }

    /// Element count.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Copies the values back to the host.
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        self.buf.read(0, self.numel())
    }
}
