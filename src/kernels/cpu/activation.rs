//! CPU reference of the activation epilogues that the WGSL kernels apply (`shaders/shared/activation.wgsl`
//! has the GPU side). Values are computed in f64 and rounded once, so the reference is as exact as f32 allows
//! and kernel errors are measured against the true function.

use crate::kernels::Act;

/// `erf(x)` in f64, accurate to ~1e-15 absolute: Taylor series below 2.5 (terms peak near 500, so about three
/// digits of the 16 are lost), the Laplace continued fraction for erfc above (converges in < 60 terms there).
pub fn erf64(x: f64) -> f64 {
    let a = x.abs();
    let r = if a < 2.5 {
        // erf(a) = 2/sqrt(pi) * sum_n (-1)^n a^(2n+1) / (n! (2n+1))
        let a2 = a * a;
        let mut term = a; // (-1)^n a^(2n+1) / n!
        let mut sum = a;
        // At a < 2.5 the terms fall below 1e-17 of the sum within ~45 terms; 200 is a hard stop (and a = 0
        // stops at once since every term is 0).
        for n in 1..200 {
            let n = n as f64;
            term *= -a2 / n;
            let t = term / (2.0 * n + 1.0);
            sum += t;
            if t.abs() <= 1e-17 * sum.abs() {
                break;
            }
        }
        sum * std::f64::consts::FRAC_2_SQRT_PI
    } else if a > 6.0 {
        1.0
    } else {
        // erfc(a) = exp(-a^2)/sqrt(pi) / (a + (1/2)/(a + 1/(a + (3/2)/(a + 2/(a + ...))))), evaluated backwards.
        let mut f = a;
        for k in (1..60).rev() {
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

/// Exact GELU, `0.5 x (1 + erf(x / sqrt 2))` (PyTorch's default `approximate='none'`).
pub fn gelu(x: f32) -> f32 {
    let x = x as f64;
    (0.5 * x * (1.0 + erf64(x * std::f64::consts::FRAC_1_SQRT_2))) as f32
}

/// SiLU, `x * sigmoid(x)`.
pub fn silu(x: f32) -> f32 {
    let x = x as f64;
    (x / (1.0 + (-x).exp())) as f32
}

/// QuickGELU, `x * sigmoid(1.702 x)` (the product `1.702 x` rounded to f32 first, as torch forms it).
pub fn quick_gelu(x: f32) -> f32 {
    let z = (1.702f32 * x) as f64;
    (x as f64 / (1.0 + (-z).exp())) as f32
}

/// Applies `act` to `x` (the kernels' epilogue).
pub fn apply(act: Act, x: f32) -> f32 {
    match act {
        Act::None => x,
        Act::Gelu => gelu(x),
        Act::Silu => silu(x),
        Act::Relu => x.max(0.0),
        Act::QuickGelu => quick_gelu(x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_matches_known_values() {
        // Values from Abramowitz & Stegun table 7.1 / high-precision references.
        let cases = [
            (0.0, 0.0),
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (2.5, 0.999_593_047_982_555),
            (3.0, 0.999_977_909_503_001_4),
            (4.0, 0.999_999_984_582_742_1),
        ];
        for (x, want) in cases {
            assert!(
                (erf64(x) - want).abs() < 1e-14,
                "erf({x}) = {} want {want}",
                erf64(x)
            );
            assert!((erf64(-x) + want).abs() < 1e-14, "erf(-{x})");
        }
        // Continuity across the switch from series to continued fraction.
        assert!((erf64(2.5 - 1e-12) - erf64(2.5)).abs() < 1e-13);
    }

    #[test]
    fn activations_have_their_defining_values() {
        assert_eq!(gelu(0.0), 0.0);
        assert!((gelu(1.0) as f64 - 0.841_344_746_068_543).abs() < 1e-7);
        assert!((gelu(-1.0) as f64 + 0.158_655_253_931_457).abs() < 1e-7);
        assert!((silu(1.0) as f64 - 0.731_058_578_630_005).abs() < 1e-7);
        // 1 / (1 + exp(-1.702)) = 0.845_795_77...
        assert!((quick_gelu(1.0) as f64 - 0.845_795_8).abs() < 1e-6);
        assert_eq!(quick_gelu(-100.0), -0.0);
        assert_eq!(apply(Act::Relu, -2.0), 0.0);
        assert_eq!(apply(Act::None, -2.0), -2.0);
    }
}
