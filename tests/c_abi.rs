//! Compiles tests/c/smoke.c against include/stdgen.h and the cdylib with -Wall -Wextra -Werror and
//! AddressSanitizer + UBSan, and runs it (the whole C path: errors, cancellation, generation, views, GLB).
//! Also checks that the header compiles as C99 and as C++17 with -Wall -Werror.

use std::path::PathBuf;
use std::process::Command;

fn lib_dir() -> PathBuf {
    // target/<profile>/deps/c_abi-<hash> -> target/<profile>
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

fn compiler(name: &str) -> Option<String> {
    Command::new(name)
        .arg("--version")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|_| name.to_string())
}

#[test]
fn header_compiles_as_c99_and_cpp17() {
    let root = env!("CARGO_MANIFEST_DIR");
    let tmp = std::env::temp_dir().join(format!("stdgen-header-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let src_c = tmp.join("h.c");
    std::fs::write(&src_c, "#include \"stdgen.h\"\nint main(void) { return (int)stdgen_abi_version() - STDGEN_ABI_VERSION; }\n").unwrap();
    let cc = compiler("cc")
        .or_else(|| compiler("gcc"))
        .expect("a C compiler (cc/gcc) is required");
    let st = Command::new(&cc)
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-fsyntax-only",
            "-I",
        ])
        .arg(format!("{root}/include"))
        .arg(&src_c)
        .status()
        .unwrap();
    assert!(st.success(), "stdgen.h does not compile as C99");
    let src_cpp = tmp.join("h.cpp");
    std::fs::write(&src_cpp, "#include \"stdgen.h\"\nint main() { return stdgen_abi_version() == STDGEN_ABI_VERSION ? 0 : 1; }\n").unwrap();
    if let Some(cxx) = compiler("c++").or_else(|| compiler("g++")) {
        let st = Command::new(cxx)
            .args([
                "-std=c++17",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-fsyntax-only",
                "-I",
            ])
            .arg(format!("{root}/include"))
            .arg(&src_cpp)
            .status()
            .unwrap();
        assert!(st.success(), "stdgen.h does not compile as C++17");
    }
}

#[test]
fn c_smoke_test_under_address_sanitizer() {
    let root = env!("CARGO_MANIFEST_DIR");
    let lib = lib_dir();
    assert!(
        lib.join("libstdgen.so").exists(),
        "libstdgen.so not found in {}",
        lib.display()
    );
    let tmp = std::env::temp_dir().join(format!("stdgen-c-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let exe = tmp.join("smoke");
    let cc = compiler("cc")
        .or_else(|| compiler("gcc"))
        .expect("a C compiler (cc/gcc) is required");
    let out = Command::new(cc)
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-g",
            "-fsanitize=address,undefined",
            "-fno-omit-frame-pointer",
            "-I",
        ])
        .arg(format!("{root}/include"))
        .arg(format!("{root}/tests/c/smoke.c"))
        .arg("-L")
        .arg(&lib)
        .arg("-lstdgen")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "compiling smoke.c failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let glb = tmp.join("smoke.glb");
    // The model part of the smoke test runs on the converted reference checkpoint.
    let weights = tmp.join("tiny.safetensors");
    let golden = format!("{root}/tests/data/golden/slrm_tiny");
    let cfg =
        stdgen::nn::config::ModelConfig::from_config_file(format!("{golden}/config.json").as_ref())
            .unwrap();
    stdgen::nn::convert::convert(
        format!("{golden}/weights.pth").as_ref(),
        &weights,
        &stdgen::nn::convert::ConvertOptions {
            config: Some(cfg),
            ..Default::default()
        },
    )
    .unwrap();
    let run = Command::new(&exe)
        .arg(&glb)
        .arg(&weights)
        // The Vulkan loader and Mesa keep process-lifetime allocations that LeakSanitizer would report;
        // our own handles are checked by the validation layer's object tracking instead.
        .env("ASAN_OPTIONS", "detect_leaks=0:abort_on_error=1")
        .env("UBSAN_OPTIONS", "halt_on_error=1:print_stacktrace=1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "smoke test failed:\n{}\n{stderr}",
        String::from_utf8_lossy(&run.stdout)
    );
    assert!(
        !stderr.contains("stdgen log 1") && !stderr.contains("validation"),
        "warnings or validation messages:\n{stderr}"
    );
    assert!(glb.exists());
}
