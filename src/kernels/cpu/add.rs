//! CPU reference of `shaders/add.wgsl`: elementwise sum (residual connections, position embeddings).

/// `out[i] = a[i] + b[i]`; the shorter length wins (the host API checks that the lengths agree).
pub fn add(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| x + y).collect()
}
