// Activation epilogues (values of `kernels::Act`: 0 none, 1 exact GELU, 2 SiLU, 3 ReLU, 4 QuickGELU).
// CPU reference: src/kernels/cpu/activation.rs.

// erfc(z) for z >= 0 with fractional error < 1.2e-7 everywhere (Numerical Recipes `erfcc`, a Chebyshev fit):
// relative accuracy matters for GELU's negative tail, where the result is a small multiple of erfc.
fn erfc_pos(z: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * z);
    let p = -z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 + t * (-0.18628806
        + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    return t * exp(p);
}

// Exact GELU written as 0.5 x erfc(-x/sqrt 2), so both tails keep their relative accuracy.
fn gelu(x: f32) -> f32 {
    let z = x * 0.70710678118654752;
    if z <= 0.0 {
        return 0.5 * x * erfc_pos(-z);
    }
    return 0.5 * x * (2.0 - erfc_pos(z));
}

fn silu(x: f32) -> f32 {
    return x / (1.0 + exp(-x));
}

// QuickGELU x * sigmoid(1.702 x) (CLIP's `quick_gelu`); exp overflows to inf for x < -52, giving -0.
fn quick_gelu(x: f32) -> f32 {
    return x / (1.0 + exp(-1.702 * x));
}

fn apply_act(act: u32, x: f32) -> f32 {
    switch act {
        case 1u: { return gelu(x); }
        case 2u: { return silu(x); }
        case 3u: { return max(x, 0.0); }
        case 4u: { return quick_gelu(x); }
        default: { return x; }
    }
}
