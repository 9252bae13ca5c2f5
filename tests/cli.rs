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

/// Runs `generate --grid 96x96x144 --out <name>` plus `args`; returns stderr and the file read back.
fn generate_small(name: &str, args: &[&str]) -> (String, gltf::Document, Vec<gltf::image::Data>) {
    let out = tmp(name);
    let r = stdgen()
        .args(["generate", "--grid", "96x96x144", "--out"])
        .arg(&out)
        .args(args)
        .env("STDGEN_VALIDATION", "0")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert!(r.status.success(), "{args:?}: {err}");
    let (doc, _, images) = gltf::import(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    (err, doc, images)
}

/// The attribute names of `mesh`'s first primitive, and its triangle count.
fn first_primitive(doc: &gltf::Document, mesh: &str) -> (Vec<String>, usize) {
    let m = doc.meshes().find(|m| m.name() == Some(mesh)).unwrap();
    let p = m.primitives().next().unwrap();
    let attrs = p
        .attributes()
        .map(|(s, _)| s.to_string())
        .collect::<Vec<_>>();
    (attrs, p.indices().unwrap().count() / 3)
}

/// With no options `generate` makes a game asset: game triangle budgets, 1024x1024 baked textures (UVs and
/// tangents, no vertex colours) and the face's iris and brow/lash primitives. `--no-textures` gives vertex
/// colours at the same budgets; `--triangles full` alone gives the full mesh with vertex colours and says so.
#[test]
fn the_default_is_a_textured_game_asset_with_a_face() {
    let (err, doc, images) = generate_small("default.glb", &[]);
    let budget = [("body", 40_000), ("cloth", 40_000), ("hair", 25_000)];
    for (name, max) in budget {
        let (attrs, tris) = first_primitive(&doc, name);
        assert!(tris > 0 && tris <= max, "{name}: {tris} triangles");
        for a in ["POSITION", "NORMAL", "TEXCOORD_0", "TANGENT"] {
            assert!(attrs.iter().any(|x| x == a), "{name}: no {a} in {attrs:?}");
        }
        assert!(!attrs.iter().any(|x| x == "COLOR_0"), "{name}: {attrs:?}");
    }
    // Base colour and normal map per layer, plus the iris and brow/lash layers, all 1024 wide or the face's.
    assert_eq!(images.len(), 3 * 2 + 2, "images");
    for img in &images[..2] {
        assert_eq!((img.width, img.height), (1024, 1024));
    }
    let body = doc.meshes().find(|m| m.name() == Some("body")).unwrap();
    let materials: Vec<_> = body
        .primitives()
        .map(|p| p.material().name().unwrap_or("").to_string())
        .collect();
    assert_eq!(materials, ["body", "iris", "brow_lash"], "{err}");
    assert!(err.contains("face: 2 eyes found"), "{err}");

    let (err, doc, images) = generate_small("colours.glb", &["--no-textures"]);
    assert!(images.is_empty());
    let colour_body = first_primitive(&doc, "body").1;
    for (name, max) in budget {
        let (attrs, tris) = first_primitive(&doc, name);
        assert!(tris > 0 && tris <= max, "{name}: {tris} triangles");
        assert!(attrs.iter().any(|x| x == "COLOR_0"), "{name}: {attrs:?}");
        assert!(
            !attrs.iter().any(|x| x == "TEXCOORD_0"),
            "{name}: {attrs:?}"
        );
    }
    assert!(
        !err.contains("face: "),
        "no face layers without textures:\n{err}"
    );

    let (err, doc, images) = generate_small("full.glb", &["--triangles", "full"]);
    assert!(images.is_empty());
    assert!(err.contains("vertex colours"), "{err}");
    let (attrs, tris) = first_primitive(&doc, "body");
    // At this grid the whole body (~19k triangles) is under the game budget, so both are the full mesh.
    assert!(
        tris == colour_body && tris > 10_000,
        "the full body mesh: {tris} triangles, {colour_body} at the game budget"
    );
    assert!(attrs.iter().any(|x| x == "COLOR_0"), "{attrs:?}");
}
