//! CPU reference of `shaders/ddim_step.wgsl`: one DDIM step, elementwise, in the same f32 operations and order.

use crate::kernels::ddim_step::DdimStepParams;

/// `prev[i]` for every `i < p.n` from the latents `sample`, the `model_output` and (read only when
/// `p.add_noise == 1`) the variance `noise`.
pub fn ddim_step(
    p: &DdimStepParams,
    sample: &[f32],
    model_output: &[f32],
    noise: &[f32],
) -> Vec<f32> {
    let mut out = vec![0.0f32; p.n as usize];
    for i in 0..p.n as usize {
        let x = sample[i];
        let m = model_output[i];
        let sa = p.sqrt_alpha_prod_t;
        let sb = p.sqrt_beta_prod_t;
        let (mut x0, eps);
        if p.prediction == 0 {
            x0 = (x - sb * m) / sa;
            eps = m;
        } else if p.prediction == 1 {
            x0 = m;
            eps = (x - sa * x0) / sb;
        } else {
            x0 = sa * x - sb * m;
            eps = sa * m + sb * x;
        }
        if p.clip == 1 {
            x0 = x0.clamp(-p.clip_range, p.clip_range);
        }
        let mut prev = p.sqrt_alpha_prod_t_prev * x0 + p.direction * eps;
        if p.add_noise == 1 {
            prev += p.std_dev_t * noise[i];
        }
        out[i] = prev;
    }
    out
}
