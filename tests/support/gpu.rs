//! Opening the test device: lavapipe in CI, always with the Khronos validation layer on.

use stdgen::gpu::{Gpu, GpuOptions};

/// A validated device for a GPU test, or `None` (test skipped) only when no Vulkan device exists and
/// `STDGEN_ALLOW_NO_GPU=1`. Validation is on unless `STDGEN_VALIDATION=0`.
pub fn test_gpu() -> Option<Gpu> {
    let validation = std::env::var("STDGEN_VALIDATION")
        .map(|v| v != "0")
        .unwrap_or(true);
    match Gpu::new(&GpuOptions {
        validation: Some(validation),
        ..Default::default()
    }) {
        Ok(g) => Some(g),
        Err(e) => {
            if std::env::var("STDGEN_ALLOW_NO_GPU").is_ok_and(|v| v == "1") {
                eprintln!("skipping GPU test: {e}");
                None
            } else {
                panic!("no usable Vulkan device ({e}); install mesa-vulkan-drivers or set STDGEN_ALLOW_NO_GPU=1");
            }
        }
    }
}

/// Panics if the validation layer reported anything on `gpu`.
pub fn assert_no_validation_messages(gpu: &Gpu) {
    let n = gpu.validation_messages();
    assert_eq!(n, 0, "the Vulkan validation layer reported {n} message(s); rerun with STDGEN_VALIDATION_STDERR=1");
}

/// Runs `f` with a validated device, then checks that neither the work nor the teardown (leak reports at
/// vkDestroyDevice) produced a validation message.
pub fn with_gpu(f: impl FnOnce(&Gpu)) {
    let Some(gpu) = test_gpu() else { return };
    let counter = gpu.validation_counter();
    f(&gpu);
    assert_no_validation_messages(&gpu);
    drop(gpu);
    assert_eq!(
        counter.count(),
        0,
        "validation messages at device teardown (leaked objects?)"
    );
}

/// A small deterministic PRNG (splitmix64) for test data.
pub struct Rng(pub u64);

impl Rng {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
}
