//! Tensors on the GPU: a buffer and a row-major shape. Ops (in `kernels/`) record into a
//! [`Recorder`](crate::gpu::Recorder) and never allocate; callers allocate outputs up front.
//!
//! Elements are float32 unless the tensor was made as a float16 weight ([`Tensor::from_slice_f16`],
//! [`Tensor::from_f16_bits`]): two halves per u32, read by the matmul and conv2d kernels as their `w`
//! operand and widened to f32 there, so sums stay f32. The element type lives on the buffer
//! ([`Buffer::dtype`]), so it travels with the weight into the strided `&Buffer` forms too.

use super::buffer::{Budget, Buffer, DType};
use super::device::Gpu;
use crate::{Error, Result};
use std::sync::Arc;

/// A contiguous row-major tensor in device memory: float32, or float16 weights ([`Tensor::dtype`]).
pub struct Tensor {
    /// The storage (at least [`DType::bytes`]`(numel)` bytes for its [`Buffer::dtype`]).
    pub buf: Buffer,
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.buf.dtype() {
            DType::F32 => write!(f, "Tensor('{}', {:?})", self.buf.name(), self.shape),
            d => write!(f, "Tensor('{}', {:?}, {d:?})", self.buf.name(), self.shape),
        }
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

    /// A float16 tensor holding `data` rounded to the nearest f16 (ties to even). Values beyond the f16
    /// range (|x| > 65504, infinities included) are refused with an [`Error::Format`] naming the tensor and
    /// the index of the first one; NaN stays NaN.
    pub fn from_slice_f16(
        gpu: &Gpu,
        budget: &Arc<Budget>,
        name: &str,
        shape: &[usize],
        data: &[f32],
    ) -> Result<Tensor> {
        let mut bits = Vec::with_capacity(data.len());
        for (i, &v) in data.iter().enumerate() {
            let h = half::f16::from_f32(v);
            if h.is_infinite() {
                return Err(Error::format(format!(
                    "tensor '{name}': value {v} at index {i} overflows float16 (largest 65504)"
                )));
            }
            bits.push(h.to_bits());
        }
        Tensor::from_f16_bits(gpu, budget, name, shape, &bits)
    }

    /// A float16 tensor from raw IEEE half bits (as an F16 safetensors file stores them, decoded to `u16`).
    pub fn from_f16_bits(
        gpu: &Gpu,
        budget: &Arc<Budget>,
        name: &str,
        shape: &[usize],
        bits: &[u16],
    ) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != bits.len() {
            return Err(Error::internal(format!(
                "tensor '{name}': shape {shape:?} needs {n} values, got {}",
                bits.len()
            )));
        }
        let words: Vec<u32> = bits
            .chunks(2)
            .map(|c| c[0] as u32 | (c.get(1).copied().unwrap_or(0) as u32) << 16)
            .collect();
        let mut buf = gpu.buffer_in(budget, name, DType::F16.bytes(n.max(1)))?;
        buf.set_dtype(DType::F16);
        buf.write(0, &words)?;
        Ok(Tensor {
            buf,
            shape: shape.to_vec(),
        })
    }

    /// Element count.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// How the elements are stored.
    pub fn dtype(&self) -> DType {
        self.buf.dtype()
    }

    /// Copies the values back to the host (f16 elements widened to f32).
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        let n = self.numel();
        match self.buf.dtype() {
            DType::F32 => self.buf.read(0, n),
            DType::F16 => {
                let words: Vec<u32> = self.buf.read(0, n.div_ceil(2))?;
                Ok(words
                    .iter()
                    .flat_map(|&w| [w as u16, (w >> 16) as u16])
                    .take(n)
                    .map(|b| half::f16::from_bits(b).to_f32())
                    .collect())
            }
        }
    }
}
