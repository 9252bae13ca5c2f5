//! The `stdgen` command line: bad input gives a named error, a distinct exit code and no output file;
//! a small generation writes a GLB.

use std::path::PathBuf;
use std::process::Command;

fn stdgen() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stdgen"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stdgen-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Runs `generate` with `args`, expects failure with `code` and a message containing `needle`, and checks
/// that no output file was written.
fn refused(args: &[&str], code: i32, needle: &str) {
    let out = tmp(&format!(
        "refused-{}.glb",
        args.join("_").replace(['/', ' '], "")
    ));
    let _ = std::fs::remove_file(&out);
    let r = stdgen()
        .arg("generate")
        .arg("--out")
        .arg(&out)
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(
        r.status.code(),
        Some(code),
        "{args:?}: exit code; stderr:\n{err}"
    );
    assert!(
        err.contains(needle),
        "{args:?}: message should name '{needle}':\n{err}"
    );
    assert!(!out.exists(), "{args:?}: an output file was written");
}

#[test]
fn bad_grids_are_refused_by_name() {
    refused(&["--grid", "0x64x96"], 2, "x = 0");
    refused(&["--grid", "64x-5x96"], 2, "'-5'");
    refused(&["--grid", "64x64"], 2, "'64x64'");
    refused(&["--grid", "99999x64x96"], 2, "x = 99999");
    refused(&["--grid", "1024x1024x1536", "--dense"], 3, "budget");
    refused(&["--grid", "64x64x96", "--budget-mib", "1"], 3, "budget");
}

#[test]
fn unknown_layers_and_devices_are_refused_by_name() {
    refused(
        &["--grid", "64x64x96", "--layers", "body,cape"],
        2,
        "'cape'",
    );
    refused(
        &["--grid", "64x64x96", "--layers", "body,body"],
        2,
        "'body' requested twice",
    );
    refused(
        &["--grid", "64x64x96", "--device", "no-such-gpu"],
        4,
        "no-such-gpu",
    );
}

#[test]
fn generate_writes_a_glb_with_one_node_per_layer() {
    let out = tmp("small.glb");
    let r = stdgen()
        .args([
            "generate",
            "--grid",
            "48x48x72",
            "--layers",
            "body,cloth,hair,whole",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("reference character"),
        "must say it uses the reference character:\n{err}"
    );
    assert!(
        err.contains("peak device memory"),
        "must report memory:\n{err}"
    );
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..4], b"glTF");
    let jlen = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let doc: serde_json::Value = serde_json::from_slice(&bytes[20..20 + jlen]).unwrap();
    let names: Vec<&str> = doc["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["body", "cloth", "hair", "whole"]);
}

#[test]
fn devices_lists_at_least_one_device() {
    let r = stdgen().arg("devices").output().unwrap();
    let out = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success());
    assert!(out.contains("max storage binding"), "{out}");
}
