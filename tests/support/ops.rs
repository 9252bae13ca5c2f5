//! Shared harness of the op tests (`tests/nn_ops_gpu.rs`, `tests/diffusion_kernels_gpu.rs`): tensors with
//! guard words after their values, seeded inputs, and the comparison every op test makes (NaN/inf, normalised
//! squared error, largest absolute difference, guard words).

use super::gpu::Rng;
use std::sync::Arc;
use stdgen::gpu::{Budget, Gpu, Tensor};

/// Guard words after every output buffer.
pub const GUARD: usize = 16;
pub const GUARD_WORD: u32 = 0xDEAD_BEEF;

/// A bound on one comparison: normalised squared error and largest absolute difference.
#[derive(Debug, Clone, Copy)]
pub struct Bound {
    /// Largest normalised squared error `sum (got - want)^2 / sum want^2`.
    pub nse: f64,
    /// Largest absolute difference.
    pub max_abs: f32,
}

pub fn budget() -> Arc<Budget> {
    Budget::new(u64::MAX)
}

pub fn input(gpu: &Gpu, b: &Arc<Budget>, name: &str, shape: &[usize], data: &[f32]) -> Tensor {
    Tensor::from_slice(gpu, b, name, shape, data).unwrap()
}

/// An output tensor whose buffer has guard words after its values.
pub fn output(gpu: &Gpu, b: &Arc<Budget>, name: &str, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let buf = gpu.buffer_in(b, name, ((n + GUARD) * 4) as u64).unwrap();
    buf.write(0, &vec![GUARD_WORD; n + GUARD]).unwrap();
    Tensor {
        buf,
        shape: shape.to_vec(),
    }
}

/// The values of `t`, after checking that its guard words are intact.
pub fn read(t: &Tensor, what: &str) -> Vec<f32> {
    let n = t.numel();
    let words: Vec<u32> = t.buf.read(0, n + GUARD).unwrap();
    assert!(
        words[n..].iter().all(|&w| w == GUARD_WORD),
        "{what}: wrote past its output"
    );
    words[..n].iter().map(|&w| f32::from_bits(w)).collect()
}

pub fn random(rng: &mut Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.uniform(lo, hi)).collect()
}

/// Checks `got` against `want`; returns (nse, max_abs) for the report. `what` names the op and its sizes.
pub fn compare(what: &str, got: &[f32], want: &[f32], bound: Bound) -> (f64, f32) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    assert!(
        want.iter().all(|v| v.is_finite()),
        "{what}: reference not finite"
    );
    if let Some(i) = got.iter().position(|v| !v.is_finite()) {
        panic!("{what}: value {i} is {} (want {})", got[i], want[i]);
    }
    let mut num = 0.0f64;
    let mut den = 0.0f64;
    let mut max_abs = 0.0f32;
    let mut worst = 0;
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let e = (g - w).abs();
        num += (e as f64) * (e as f64);
        den += (w as f64) * (w as f64);
        if e > max_abs {
            max_abs = e;
            worst = i;
        }
    }
    let nse = if den > 0.0 { num / den } else { num };
    assert!(
        nse <= bound.nse && max_abs <= bound.max_abs,
        "{what}: nse {nse:.3e} (bound {:.1e}), max abs {max_abs:.3e} (bound {:.1e}) at {worst}: got {} want {}",
        bound.nse,
        bound.max_abs,
        got[worst],
        want[worst]
    );
    (nse, max_abs)
}

/// Largest measured error over a table's cases, printed so the bounds can be reviewed (`--nocapture`).
pub fn report(op: &str, errs: &[(f64, f32)]) {
    let nse = errs.iter().map(|e| e.0).fold(0.0, f64::max);
    let abs = errs.iter().map(|e| e.1).fold(0.0, f32::max);
    println!(
        "{op}: {} cases, worst nse {nse:.3e}, worst max abs {abs:.3e}",
        errs.len()
    );
}
