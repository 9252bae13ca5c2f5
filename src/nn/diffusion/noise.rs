//! A seeded source of standard normal draws, so that runs without caller-supplied noise are reproducible.
//!
//! The generator is xoshiro256** seeded through splitmix64 (the seeding its authors recommend); each pair of
//! draws comes from one Box-Muller transform evaluated in f64 and rounded to f32. The sequence for a seed is
//! fixed by this file alone (no platform RNG, no float environment beyond IEEE f64 `ln`/`sqrt`/`sin`/`cos`);
//! it is NOT torch's generator, so the same seed does not reproduce a PyTorch run (tests feed the reference
//! run's own draws instead).

/// Deterministic N(0, 1) draws for a seed.
#[derive(Debug, Clone)]
pub struct GaussianNoise {
    s: [u64; 4],
    spare: Option<f64>,
}

fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl GaussianNoise {
    /// The source for `seed` (every seed, 0 included, gives a valid non-zero state).
    pub fn new(seed: u64) -> GaussianNoise {
        let mut x = seed;
        let s = [
            splitmix64(&mut x),
            splitmix64(&mut x),
            splitmix64(&mut x),
            splitmix64(&mut x),
        ];
        GaussianNoise { s, spare: None }
    }

    /// Next 64 random bits (xoshiro256**).
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// The next standard normal draw in f64.
    pub fn next_f64(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // 1 - u lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        self.spare = Some(r * a.sin());
        r * a.cos()
    }

    /// Fills `out` with draws rounded to f32.
    pub fn fill(&mut self, out: &mut [f32]) {
        for v in out {
            *v = self.next_f64() as f32;
        }
    }

    /// `n` draws rounded to f32.
    pub fn draw(&mut self, n: usize) -> Vec<f32> {
        let mut v = vec![0.0; n];
        self.fill(&mut v);
        v
    }
}
