// One DDIM step (diffusers 0.27.2 `DDIMScheduler.step`), elementwise: the latents `sample` and the model
// output give the predicted clean sample x0 and noise eps, and
//     prev = sqrt(a_prev) * x0 + sqrt(1 - a_prev - std^2) * eps (+ std * noise when eta > 0).
// The per-step scalars (square roots of the alpha products, the direction and noise factors) come from the
// host, computed in f32 as torch computes them, so each element sees the same f32 operations in the same order
// as the reference. One value per invocation over a 1-D or 2-D grid (i = gid.x + gid.y * nwg.x * 256).
// `out` may be the same buffer as `sample` (in-place update of the latents): each invocation reads its element
// before writing it. `noise` is only read when `add_noise` is 1 (the host binds any buffer otherwise).

struct Params {
    n: u32,
    // 0 epsilon, 1 sample, 2 v_prediction.
    prediction: u32,
    add_noise: u32,
    clip: u32,
    sqrt_alpha_prod_t: f32,
    sqrt_beta_prod_t: f32,
    sqrt_alpha_prod_t_prev: f32,
    direction: f32,
    std_dev_t: f32,
    clip_range: f32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> sample: array<f32>;
@group(0) @binding(1) var<storage, read> model_output: array<f32>;
@group(0) @binding(2) var<storage, read> noise: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i >= params.n {
        return;
    }
    let x = sample[i];
    let m = model_output[i];
    let sa = params.sqrt_alpha_prod_t;
    let sb = params.sqrt_beta_prod_t;
    var x0: f32;
    var eps: f32;
    if params.prediction == 0u {
        x0 = (x - sb * m) / sa;
        eps = m;
    } else if params.prediction == 1u {
        x0 = m;
        eps = (x - sa * x0) / sb;
    } else {
        x0 = sa * x - sb * m;
        eps = sa * m + sb * x;
    }
    if params.clip == 1u {
        x0 = clamp(x0, -params.clip_range, params.clip_range);
    }
    var prev = params.sqrt_alpha_prod_t_prev * x0 + params.direction * eps;
    if params.add_noise == 1u {
        prev = prev + params.std_dev_t * noise[i];
    }
    out[i] = prev;
}
