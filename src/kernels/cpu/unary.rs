//! CPU reference of `shaders/unary.wgsl`: an activation applied elementwise.

use crate::kernels::cpu::activation::apply;
use crate::kernels::Act;

/// `out[i] = act(x[i])`.
pub fn unary(x: &[f32], act: Act) -> Vec<f32> {
    x.iter().map(|&v| apply(act, v)).collect()
}
