//! Opening the test device: lavapipe in CI, always with the Khronos validation layer on.
//!
//! A GPU test runs or fails. The only exception is a machine that has no Vulkan device at all (no loader,
//! no driver, or no usable device listed) AND `STDGEN_ALLOW_NO_GPU=1`: the test is then reported as
//! skipped, never as a silent pass: a `SKIPPED <test>: <reason>` line on stderr and the same line appended to
//! `<target>/stdgen-skipped-tests.txt` (or `$STDGEN_SKIP_LOG`), which `scripts/test` prints and counts.
//! Any other failure to open a device (a missing validation layer, a device that exists but cannot be
//! opened, a `STDGEN_DEVICE` that names nothing) fails the test. `scripts/test` refuses
//! `STDGEN_ALLOW_NO_GPU` altogether.

use std::io::Write;
use std::path::PathBuf;
use stdgen::gpu::{Gpu, GpuOptions};
use stdgen::Error;

/// A validated device for a GPU test, or `None` (the test is skipped, and says so) only when this machine
/// has no Vulkan device at all and `STDGEN_ALLOW_NO_GPU=1`. Validation is on unless `STDGEN_VALIDATION=0`.
pub fn test_gpu() -> Option<Gpu> {
    let validation = std::env::var("STDGEN_VALIDATION")
        .map(|v| v != "0")
        .unwrap_or(true);
    let e = match Gpu::new(&GpuOptions {
        validation: Some(validation),
        ..Default::default()
    }) {
        Ok(g) => return Some(g),
        Err(e) => e,
    };
    let allow = std::env::var("STDGEN_ALLOW_NO_GPU").is_ok_and(|v| v == "1");
    match no_vulkan_device(&e) {
        Some(reason) if allow => {
            report_skip(&reason);
            None
        }
        Some(reason) => panic!(
            "no Vulkan device ({reason}; opening one said: {e}); install mesa-vulkan-drivers, or set \
             STDGEN_ALLOW_NO_GPU=1 outside CI to report GPU tests as skipped"
        ),
        None => panic!(
            "this machine has a Vulkan device but the test could not open it: {e} (install \
             vulkan-validationlayers for the validation layer; STDGEN_ALLOW_NO_GPU never skips this)"
        ),
    }
}

/// Why this machine has no Vulkan device at all, or `None` if it has one (so `e`, the error of opening it,
/// is a real failure). Asked independently of `e`'s variant, since a missing validation layer is also
/// reported as [`Error::NoDevice`].
fn no_vulkan_device(e: &Error) -> Option<String> {
    if !matches!(e, Error::NoDevice(_)) {
        return None;
    }
    match Gpu::devices() {
        // No loader, or no driver (vkCreateInstance: ERROR_INCOMPATIBLE_DRIVER).
        Err(Error::NoDevice(m)) => Some(m),
        Err(_) => None,
        Ok(list) if !list.iter().any(|d| d.usable()) => Some(format!(
            "{} Vulkan device(s) listed, none usable (compute queue, Vulkan 1.1)",
            list.len()
        )),
        Ok(_) => None,
    }
}

/// `<test binary>::<test>`: libtest runs each test on a thread named after it.
fn test_name() -> String {
    let bin = std::env::current_exe()
        .ok()
        .and_then(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .map(|s| match s.rsplit_once('-') {
            Some((name, hash)) if hash.chars().all(|c| c.is_ascii_hexdigit()) => name.to_string(),
            _ => s,
        })
        .unwrap_or_default();
    let thread = std::thread::current();
    format!("{bin}::{}", thread.name().unwrap_or("<unnamed thread>"))
}

/// The skip log: `$STDGEN_SKIP_LOG`, else `stdgen-skipped-tests.txt` in the target directory (the test
/// binary is `<target>/<profile>/deps/<name>-<hash>`).
pub fn skip_log_path() -> PathBuf {
    if let Some(p) = std::env::var_os("STDGEN_SKIP_LOG") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().expect("path of the test binary");
    let target = exe
        .ancestors()
        .nth(3)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/target")));
    target.join("stdgen-skipped-tests.txt")
}

fn report_skip(reason: &str) {
    let line = format!("SKIPPED {}: {reason}", test_name());
    eprintln!("{line}");
    let path = skip_log_path();
    let written = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| writeln!(f, "{line}"));
    if let Err(err) = written {
        panic!(
            "{line}; and the skip could not be recorded in {}: {err}",
            path.display()
        );
    }
}

/// Panics if the validation layer reported anything on `gpu`.
pub fn assert_no_validation_messages(gpu: &Gpu) {
    let n = gpu.validation_messages();
    assert_eq!(n, 0, "the Vulkan validation layer reported {n} message(s); rerun with STDGEN_VALIDATION_STDERR=1");
}

/// Runs `f` with a validated device, then checks that neither the work nor the teardown (leak reports at
/// vkDestroyDevice) produced a validation message. Without a device see [`test_gpu`].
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
