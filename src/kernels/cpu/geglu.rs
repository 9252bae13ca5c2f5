//! CPU reference of `shaders/geglu.wgsl`: GEGLU's activation `a * gelu(gate)`, `a, gate = x.chunk(2, -1)`.

use super::activation::gelu;

/// `x` `[m, 2d]` to `[m, d]`: `out[r, j] = x[r, j] * gelu(x[r, d + j])` (GELU in f64, rounded once; the
/// product in f32, as torch).
pub fn geglu(x: &[f32], m: usize, d: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; m * d];
    // One iteration per invocation of the kernel.
    for (i, o) in out.iter_mut().enumerate() {
        let (r, j) = (i / d, i % d);
        let a = x[2 * r * d + j];
        let gate = x[2 * r * d + d + j];
        *o = a * gelu(gate);
    }
    out
}
