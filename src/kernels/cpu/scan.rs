//! CPU reference of `shaders/scan.wgsl`: exclusive prefix sum with the total appended.

/// Exclusive prefix sum of `values` (wrapping u32 arithmetic, like the GPU), followed by the total.
pub fn scan(values: &[u32]) -> Vec<u32> {
    let mut out = Vec::with_capacity(values.len() + 1);
    let mut run = 0u32;
    for &v in values {
        out.push(run);
        run = run.wrapping_add(v);
    }
    out.push(run);
    out
}
