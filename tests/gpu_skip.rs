//! The rules of `tests/support/gpu.rs` for machines without a usable GPU, checked by running this binary's
//! `probe` test in a child process under a Vulkan loader that finds no driver, or no validation layer:
//! - no Vulkan device at all: the test fails, unless `STDGEN_ALLOW_NO_GPU=1`, which reports it as
//!   `SKIPPED <test>: <reason>` on stderr and in the skip log;
//! - a device but no validation layer: the test fails even with `STDGEN_ALLOW_NO_GPU=1`.

mod support;

use std::path::PathBuf;
use std::process::Command;
use support::gpu::with_gpu;

/// Opens the test device (in the child: under whatever loader environment the parent set).
#[test]
fn probe() {
    let mut ran = false;
    with_gpu(|_| ran = true);
    if std::env::var_os("STDGEN_PROBE_EXPECT_SKIP").is_none() {
        assert!(ran, "with_gpu did not run its closure");
    }
}

struct Run {
    ok: bool,
    stderr: String,
    skip_log: String,
}

fn run_probe(name: &str, env: &[(&str, &str)]) -> Run {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("gpu-skip-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("skipped.txt");
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", "probe", "--nocapture", "--test-threads", "1"])
        .env("STDGEN_SKIP_LOG", &log)
        .env("STDGEN_VALIDATION", "1")
        .env_remove("STDGEN_ALLOW_NO_GPU")
        .env_remove("STDGEN_DEVICE");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap();
    let r = Run {
        ok: out.status.success(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        skip_log: std::fs::read_to_string(&log).unwrap_or_default(),
    };
    println!(
        "--- {name}: success {}\n{}--- skip log:\n{}",
        r.ok, r.stderr, r.skip_log
    );
    r
}

/// A loader that finds no driver: `VK_DRIVER_FILES` (and the older `VK_ICD_FILENAMES`) naming none.
const NO_DRIVER: [(&str, &str); 2] = [
    ("VK_DRIVER_FILES", "/nonexistent/stdgen-no-driver.json"),
    ("VK_ICD_FILENAMES", "/nonexistent/stdgen-no-driver.json"),
];

#[test]
fn no_vulkan_device_fails_unless_allowed_and_then_is_reported_as_skipped() {
    let r = run_probe("no-device", &NO_DRIVER);
    assert!(!r.ok, "no device and no STDGEN_ALLOW_NO_GPU must fail");
    assert!(r.stderr.contains("no Vulkan device"), "{}", r.stderr);
    assert!(r.skip_log.is_empty(), "a failure is not a skip");

    let mut env = NO_DRIVER.to_vec();
    env.extend([
        ("STDGEN_ALLOW_NO_GPU", "1"),
        ("STDGEN_PROBE_EXPECT_SKIP", "1"),
    ]);
    let r = run_probe("no-device-allowed", &env);
    assert!(r.ok, "an allowed skip passes, and says so");
    let line = "SKIPPED gpu_skip::probe: ";
    assert!(
        r.stderr.contains(line),
        "stderr lacks '{line}':\n{}",
        r.stderr
    );
    let lines: Vec<&str> = r.skip_log.lines().collect();
    assert_eq!(lines.len(), 1, "one skip recorded: {lines:?}");
    assert!(lines[0].starts_with(line), "{lines:?}");
}

#[test]
fn missing_validation_layer_fails_even_when_skips_are_allowed() {
    // Needs a device (without one this test is itself skipped, and says so).
    if support::gpu::test_gpu().is_none() {
        return;
    }
    // The explicit-layer search path replaced by an empty folder: lavapipe is there, the layer is not.
    let empty = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("no-vulkan-layers");
    std::fs::create_dir_all(&empty).unwrap();
    let empty = empty.to_str().unwrap();
    let r = run_probe(
        "no-layer-allowed",
        &[
            ("VK_LAYER_PATH", empty),
            ("STDGEN_ALLOW_NO_GPU", "1"),
            ("STDGEN_PROBE_EXPECT_SKIP", "1"),
        ],
    );
    assert!(!r.ok, "a missing validation layer must fail, not skip");
    assert!(
        r.stderr.contains("VK_LAYER_KHRONOS_validation"),
        "{}",
        r.stderr
    );
    assert!(!r.stderr.contains("SKIPPED"), "{}", r.stderr);
    assert!(r.skip_log.is_empty(), "{}", r.skip_log);
}
