// Elementwise activation out = act(x), act as in `kernels::Act` (0 none, 1 exact GELU, 2 SiLU, 3 ReLU).
// WGSL has no erf: Abramowitz-Stegun 7.1.26 (|error| <= 1.5e-7) keeps GELU within f32 noise of the exact
// function at the sizes activations take.

struct Params {
    n: u32,
    act: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

fn erf_approx(v: f32) -> f32 {
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = ((((1.061405429 * t - 1.453152027) * t + 1.421413741) * t - 0.284496736) * t + 0.254829592) * t;
    let r = 1.0 - poly * exp(-a * a);
    return select(r, -r, v < 0.0);
}

fn activate(act: u32, v: f32) -> f32 {
    switch act {
        case 1u: {
            return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752));
        }
        case 2u: {
            return v / (1.0 + exp(-v));
        }
        case 3u: {
            return max(v, 0.0);
        }
        default: {
            return v;
        }
    }
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i < params.n {
        out[i] = activate(params.act, x[i]);
    }
}
