//! CPU reference of the activations used in kernel epilogues ([`Act`]): exact (erf) GELU, SiLU, ReLU.
//! Evaluated in f64 and rounded once, so the reference is as close to the true function as f32 allows.

use crate::kernels::Act;

/// erf(x) in f64: Taylor series near 0 (where it converges fast and cancels little), continued fraction
/// for erfc in the tails (where the series would lose every digit).
fn erf64(x: f64) -> f64 {
    let a = x.abs();
    let r = if a < 3.0 {
        // erf(x) = 2/sqrt(pi) * sum_n (-1)^n x^(2n+1) / (n! (2n+1)); terms peak near n = x^2, at most ~170
        // for |x| < 3, so ~3 of f64's 16 digits are lost.
        let x2 = a * a;
        let mut term = a;
        let mut sum = a;
        let mut n = 0.0;
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= -x2 / n;
            sum += term / (2.0 * n + 1.0);
        }
        sum * std::f64::consts::FRAC_2_SQRT_PI
    } else {
        // erfc(x) = exp(-x^2)/sqrt(pi) / (x + (1/2)/(x + 1/(x + (3/2)/(x + ...)))), evaluated bottom-up.
        let mut f = a;
        for k in (1..=60).rev() {
            f = a + (k as f64 * 0.5) / f;
        }
        1.0 - (-a * a).exp() / (std::f64::consts::PI.sqrt() * f)
    };
    if x < 0.0 {
        -r
    } else {
        r
    }
}

/// Exact GELU: `x * (1 + erf(x / sqrt 2)) / 2` (PyTorch's default, `approximate='none'`).
pub fn gelu(x: f32) -> f32 {
    let x = x as f64;
    (0.5 * x * (1.0 + erf64(x * std::f64::consts::FRAC_1_SQRT_2))) as f32
}

/// SiLU: `x * sigmoid(x)`.
pub fn silu(x: f32) -> f32 {
    let x = x as f64;
    (x / (1.0 + (-x).exp())) as f32
}

/// Applies `act` to one value.
pub fn apply(act: Act, x: f32) -> f32 {
    match act {
        Act::None => x,
        Act::Gelu => gelu(x),
        Act::Silu => silu(x),
        Act::Relu => x.max(0.0),
    }
}
