//! CPU reference of `shaders/templates/matmul.wgsl` and `matmul_broadcast.wgsl`: `y = act(x · Wᵀ + b) (+ r)`
//! with W in PyTorch Linear layout `[out, in]`. Accumulates in f64 in k order, so it is a reference to
//! measure the GPU's f32 sums against; with f16 weights, apply it to [`f16_rounded`] weights.

use super::activation;
use crate::kernels::Act;

/// `act(x[m,k] · w[n,k]ᵀ + bias[n])` as `[m, n]`, row-major. Sums in f64, k ascending; the bias is added and
/// the activation applied before rounding to f32 (the GPU adds them to its f32 sum, in the same order).
pub fn matmul(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    m: usize,
    k: usize,
    n: usize,
    act: Act,
) -> Vec<f32> {
    assert_eq!(x.len(), m * k, "matmul: x is not [{m}, {k}]");
    assert_eq!(w.len(), n * k, "matmul: w is not [{n}, {k}]");
    if let Some(b) = bias {
        assert_eq!(b.len(), n, "matmul: bias is not [{n}]");
    }
    let mut y = vec![0.0f32; m * n];
    for row in 0..m {
        let xr = &x[row * k..(row + 1) * k];
        for col in 0..n {
            let wr = &w[col * k..(col + 1) * k];
            let mut acc = 0.0f64;
            for kk in 0..k {
                acc += xr[kk] as f64 * wr[kk] as f64;
            }
            if let Some(b) = bias {
                acc += b[col] as f64;
            }
            y[row * n + col] = activation::apply(act, acc as f32);
        }
    }
    y
}

/// [`matmul`] followed by the residual epilogue `y += r` (r has y's shape), as the kernel's `has_residual`.
#[allow(clippy::too_many_arguments)]
pub fn matmul_residual(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    residual: &[f32],
    m: usize,
    k: usize,
    n: usize,
    act: Act,
) -> Vec<f32> {
    assert_eq!(residual.len(), m * n, "matmul: residual is not [{m}, {n}]");
    let mut y = matmul(x, w, bias, m, k, n, act);
    for (y, r) in y.iter_mut().zip(residual) {
        *y += r;
    }
    y
}

/// `w` rounded to float16 (nearest, ties to even) and widened back, as
/// [`Tensor::from_slice_f16`](crate::gpu::Tensor::from_slice_f16) stores a weight. The reference of a matmul
/// or conv2d with f16 weights is the f32 reference on these values: the kernels widen each weight to f32
/// exactly and sum in f32, so the f32 bounds hold unchanged.
pub fn f16_rounded(w: &[f32]) -> Vec<f32> {
    w.iter().map(|&v| half::f16::from_f32(v).to_f32()).collect()
}
