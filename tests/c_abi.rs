//! The C ABI from C: tests/c/smoke.c (the whole path: errors, cancellation, generation, every borrowed
//! array read to its end, GLB writes that leave nothing behind on failure) and tests/c/threads.c (several
//! threads sharing one context and one model, some cancelling), compiled against include/stdgen.h and the
//! cdylib with -Wall -Wextra -Werror, AddressSanitizer + UBSan, and run under LeakSanitizer with
//! tests/c/lsan.supp (the Vulkan driver's own leaks only). Also checks that the header compiles as C99 and
//! as C++17 with -Wall -Werror: both compilers are required, a missing one fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn lib_dir() -> PathBuf {
    // target/<profile>/deps/c_abi-<hash> -> target/<profile>
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

fn compiler(names: &[&str], what: &str) -> String {
    for name in names {
        let ok = Command::new(name)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return name.to_string();
        }
    }
    panic!(
        "{what} is required ({} not found; Debian: apt install gcc g++, or run scripts/setup)",
        names.join("/")
    );
}

fn cc() -> String {
    compiler(&["cc", "gcc"], "a C compiler")
}

fn scratch() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("c_abi-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn header_compiles_as_c99_and_cpp17() {
    let tmp = scratch();
    let src_c = tmp.join("h.c");
    std::fs::write(&src_c, "#include \"stdgen.h\"\nint main(void) { return (int)stdgen_abi_version() - STDGEN_ABI_VERSION; }\n").unwrap();
    let st = Command::new(cc())
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-fsyntax-only",
            "-I",
        ])
        .arg(format!("{ROOT}/include"))
        .arg(&src_c)
        .status()
        .unwrap();
    assert!(st.success(), "stdgen.h does not compile as C99");
    let src_cpp = tmp.join("h.cpp");
    std::fs::write(&src_cpp, "#include \"stdgen.h\"\nint main() { return stdgen_abi_version() == STDGEN_ABI_VERSION ? 0 : 1; }\n").unwrap();
    let st = Command::new(compiler(&["c++", "g++"], "a C++ compiler"))
        .args([
            "-std=c++17",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-fsyntax-only",
            "-I",
        ])
        .arg(format!("{ROOT}/include"))
        .arg(&src_cpp)
        .status()
        .unwrap();
    assert!(st.success(), "stdgen.h does not compile as C++17");
}

/// Compiles `tests/c/<name>.c` with the sanitizers against the cdylib.
fn build(name: &str, std: &str, extra: &[&str]) -> PathBuf {
    build_file(&format!("{ROOT}/tests/c/{name}.c"), name, std, extra)
}

/// Compiles the C file `src` to `scratch()/<name>` with the sanitizers against the cdylib.
fn build_file(src: &str, name: &str, std: &str, extra: &[&str]) -> PathBuf {
    build_with(&cc(), src, name, std, extra)
}

/// Compiles `src` with `compiler` to `scratch()/<name>` with the sanitizers against the cdylib.
fn build_with(compiler: &str, src: &str, name: &str, std: &str, extra: &[&str]) -> PathBuf {
    let lib = lib_dir();
    assert!(
        lib.join("libstdgen.so").exists(),
        "libstdgen.so not found in {} (cargo build --release first)",
        lib.display()
    );
    let exe = scratch().join(name);
    let out = Command::new(compiler)
        .arg(format!("-std={std}"))
        .args([
            "-Wall",
            "-Wextra",
            "-Werror",
            "-g",
            "-fsanitize=address,undefined",
            "-fno-omit-frame-pointer",
        ])
        .args(extra)
        .arg("-I")
        .arg(format!("{ROOT}/include"))
        .arg("-I")
        .arg(format!("{ROOT}/tests/c"))
        .arg(src)
        .arg("-L")
        .arg(&lib)
        .arg("-lstdgen")
        .arg("-lm")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "compiling {name}.c failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// The converted reference checkpoint, made once per test process.
fn weights() -> &'static Path {
    static W: OnceLock<PathBuf> = OnceLock::new();
    W.get_or_init(|| {
        let path = scratch().join("tiny.safetensors");
        let golden = format!("{ROOT}/tests/data/golden/slrm_tiny");
        let cfg = stdgen::nn::config::ModelConfig::from_config_file(
            format!("{golden}/config.json").as_ref(),
        )
        .unwrap();
        stdgen::nn::convert::convert(
            format!("{golden}/weights.pth").as_ref(),
            &path,
            &stdgen::nn::convert::ConvertOptions {
                config: Some(cfg),
                ..Default::default()
            },
        )
        .unwrap();
        path
    })
}

/// The lavapipe ICD library, from its loader manifest.
fn lavapipe_library() -> Option<PathBuf> {
    let dir = std::fs::read_dir("/usr/share/vulkan/icd.d").ok()?;
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.starts_with("lvp_icd") {
            continue;
        }
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(e.path()).ok()?).ok()?;
        let lib = PathBuf::from(json["ICD"]["library_path"].as_str()?);
        if lib.exists() {
            return Some(lib);
        }
    }
    None
}

/// Runs a sanitized test program with LeakSanitizer on and the driver's leaks suppressed; fails on any
/// sanitizer report. Returns the program's output.
fn run_sanitized(exe: &Path, args: &[&std::ffi::OsStr]) -> Output {
    let supp = format!("{ROOT}/tests/c/lsan.supp");
    let mut cmd = Command::new(exe);
    cmd.args(args)
        .env("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=1")
        .env(
            "LSAN_OPTIONS",
            format!("suppressions={supp}:print_suppressions=1"),
        )
        .env("UBSAN_OPTIONS", "halt_on_error=1:print_stacktrace=1");
    // Keep the driver loaded to the end, so LeakSanitizer can name its module in the stacks the suppression
    // file matches. The sanitizer runtime must come first in the preload list.
    match lavapipe_library() {
        Some(lvp) => {
            let asan = Command::new(cc())
                .arg("-print-file-name=libasan.so")
                .output()
                .unwrap();
            let asan = String::from_utf8_lossy(&asan.stdout).trim().to_string();
            assert!(
                Path::new(&asan).is_absolute(),
                "libasan.so not found: {asan}"
            );
            cmd.env("LD_PRELOAD", format!("{asan} {}", lvp.display()));
        }
        None => println!("lavapipe not installed: its leaks, if any, are not suppressed"),
    }
    let run = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    println!("{stdout}");
    // LeakSanitizer's table of what the suppressions matched.
    if let Some(i) = stderr.find("Suppressions used:") {
        println!("{}", &stderr[i..]);
    }
    assert!(
        run.status.success(),
        "{} failed ({}):\n{stdout}\n{stderr}",
        exe.display(),
        run.status
    );
    for report in [
        "ERROR: LeakSanitizer",
        "ERROR: AddressSanitizer",
        "runtime error:",
    ] {
        assert!(!stderr.contains(report), "sanitizer report:\n{stderr}");
    }
    assert!(
        !stderr.contains("stdgen log 1") && !stderr.contains("validation"),
        "warnings or validation messages:\n{stderr}"
    );
    run
}

#[test]
fn c_smoke_test_under_address_and_leak_sanitizer() {
    let exe = build("smoke", "c99", &[]);
    let glb = scratch().join("smoke.glb");
    let _ = std::fs::remove_file(&glb);
    run_sanitized(&exe, &[glb.as_os_str(), weights().as_os_str()]);
    assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
}

#[test]
fn c_threads_share_one_context_and_model() {
    let exe = build("threads", "c11", &["-pthread"]);
    let run = run_sanitized(&exe, &[weights().as_os_str()]);
    assert!(
        String::from_utf8_lossy(&run.stdout).contains("all checks passed"),
        "the program did not finish its checks"
    );
}

#[test]
fn c_jobs_run_concurrently_cancel_and_destroy_while_running() {
    let exe = build("jobs", "c11", &["-pthread"]);
    let run = run_sanitized(&exe, &[weights().as_os_str()]);
    assert!(
        String::from_utf8_lossy(&run.stdout).contains("all checks passed"),
        "the program did not finish its checks"
    );
}

#[test]
fn c_structs_at_minimum_smaller_and_bigger_sizes() {
    let exe = build("structs", "c11", &[]);
    let run = run_sanitized(&exe, &[weights().as_os_str()]);
    assert!(
        String::from_utf8_lossy(&run.stdout).contains("all checks passed"),
        "the program did not finish its checks"
    );
}

/// The functions include/stdgen.h declares, each checked to carry `STDGEN_API`.
fn header_functions() -> std::collections::BTreeSet<String> {
    let header = std::fs::read_to_string(format!("{ROOT}/include/stdgen.h")).unwrap();
    let mut names = std::collections::BTreeSet::new();
    // cbindgen puts the prefix on a line of its own before a long declaration.
    let mut api_line = false;
    for line in header.lines() {
        let t = line.trim_start();
        let after_api = std::mem::replace(&mut api_line, t == "STDGEN_API");
        if t.starts_with("//") || t.starts_with('#') || t.starts_with('*') || t.starts_with("/*") {
            continue;
        }
        if t.starts_with("typedef") || line.starts_with(' ') {
            continue; // callback types; parameters and struct fields are indented
        }
        let Some(open) = t.find('(') else { continue };
        let before = &t[..open];
        let name = before
            .rsplit(|c: char| !(c.is_alphanumeric() || c == '_'))
            .next()
            .unwrap_or("");
        if !name.starts_with("stdgen_") {
            continue;
        }
        assert!(
            t.starts_with("STDGEN_API ") || after_api,
            "include/stdgen.h declares {name} without STDGEN_API: {line}"
        );
        names.insert(name.to_string());
    }
    names
}

#[test]
fn the_library_exports_exactly_the_header_functions() {
    let declared = header_functions();
    assert!(
        declared.len() >= 20 && declared.contains("stdgen_job_destroy"),
        "header parse found only {declared:?}"
    );
    let lib = lib_dir().join("libstdgen.so");
    let out = Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(&lib)
        .output()
        .expect("nm is required (Debian: binutils)");
    assert!(out.status.success(), "nm failed on {}", lib.display());
    let text = String::from_utf8_lossy(&out.stdout);
    let exported: std::collections::BTreeSet<String> = text
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2))
        .map(|s| s.split('@').next().unwrap_or(s).to_string())
        .collect();
    // Nothing else: no Rust symbols, no allocator or unwinder symbols (the cdylib's version script keeps
    // only the #[no_mangle] extern "C" functions).
    assert_eq!(
        exported,
        declared,
        "exported but not declared: {:?}; declared but not exported: {:?}",
        exported.difference(&declared).collect::<Vec<_>>(),
        declared.difference(&exported).collect::<Vec<_>>()
    );
}

#[test]
fn c_copy_out_in_every_frame_winding_and_format() {
    let exe = build("copy", "c11", &[]);
    let run = run_sanitized(&exe, &[]);
    assert!(
        String::from_utf8_lossy(&run.stdout).contains("all checks passed"),
        "the program did not finish its checks"
    );
}

#[test]
fn example_hello_c_runs_the_whole_integration() {
    let exe = build_file(&format!("{ROOT}/examples/hello.c"), "hello", "c99", &[]);
    let glb = scratch().join("hello.glb");
    let _ = std::fs::remove_file(&glb);
    let run = run_sanitized(&exe, &[glb.as_os_str()]);
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(
        out.contains("layer 'body'") && out.contains("16-bit indices") && out.contains("saved"),
        "unexpected output:\n{out}"
    );
    assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
}

#[test]
fn cpp_wrapper_with_and_without_exceptions() {
    let cxx = compiler(&["c++", "g++"], "a C++ compiler");
    let src = format!("{ROOT}/tests/c/wrapper.cpp");
    for (name, extra) in [
        ("wrapper", &["-pedantic"][..]),
        (
            "wrapper_noexcept",
            &["-pedantic", "-fno-exceptions", "-DSTDGEN_HPP_NO_EXCEPTIONS"][..],
        ),
    ] {
        let exe = build_with(&cxx, &src, name, "c++17", extra);
        let glb = scratch().join(format!("{name}.glb"));
        let _ = std::fs::remove_file(&glb);
        let run = run_sanitized(&exe, &[glb.as_os_str()]);
        assert!(
            String::from_utf8_lossy(&run.stdout).contains("all checks passed"),
            "{name} did not finish its checks"
        );
        assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
    }
}

/// tests/c/textures.c (generation options, the grown layer view, texture views, UV and tangent copy-out
/// from C), then the first texture's texels as C read them against the PNG the GLB embeds for it (the
/// body's base colour), decoded by the gltf crate.
#[test]
fn c_textures_options_views_and_copies() {
    let exe = build("textures", "c11", &[]);
    let raw = scratch().join("texture0.rgba");
    let glb = scratch().join("textures.glb");
    let _ = std::fs::remove_file(&raw);
    let _ = std::fs::remove_file(&glb);
    let t0 = std::time::Instant::now();
    run_sanitized(&exe, &[raw.as_os_str(), glb.as_os_str()]);
    println!("textures.c ran in {:.1} s", t0.elapsed().as_secs_f64());
    let texels = std::fs::read(&raw).unwrap();
    let (doc, _, images) = gltf::import(&glb).unwrap();
    let body = doc
        .meshes()
        .find(|m| m.name() == Some("body"))
        .expect("a body mesh");
    let prim = body.primitives().next().unwrap();
    let info = prim
        .material()
        .pbr_metallic_roughness()
        .base_color_texture()
        .expect("the body has a base colour texture");
    let img = &images[info.texture().source().index()];
    assert_eq!((img.width, img.height), (256, 256));
    assert_eq!(img.format, gltf::image::Format::R8G8B8A8);
    assert_eq!(img.pixels.len(), texels.len());
    let differ = img
        .pixels
        .iter()
        .zip(&texels)
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(
        differ, 0,
        "{differ} bytes of the C texture view differ from the GLB's PNG"
    );
}
