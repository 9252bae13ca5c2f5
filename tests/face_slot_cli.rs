//! The learned-model slot through the CLI (lavapipe, validation on): `stdgen generate --face-input-out`
//! writes crop.png, classes.png and crop_to_uv.json; `stdgen face` on that crop gives three layers that
//! `--face-layers` applies (the GLB is then byte-identical to the one without them: the same layers, the
//! same merge); an iris moved 3 pixels changes the GLB; a transparent iris and a layer of the wrong size
//! are refused with the file and the value named, and no GLB is written.

use std::path::Path;
use std::process::{Command, Output};

fn generate(out: &Path, extra: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args([
            "generate",
            "--grid",
            "64x64x96",
            "--layers",
            "body",
            "--texture-size",
            "512",
            "--triangles",
            "8000",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .env("STDGEN_VALIDATION", "1")
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    err
}

fn rgba(path: &Path) -> (u32, u32, Vec<u8>) {
    let i = stdgen::face::files::read_rgba8(path).unwrap();
    (i.width, i.height, i.pixels)
}

#[test]
fn face_slot_cli_input_out_and_layers() {
    let dir = std::env::temp_dir().join(format!("stdgen_face_slot_cli_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("input");
    let plain = dir.join("plain.glb");
    ok(&generate(
        &plain,
        &["--face-input-out".as_ref(), input.as_os_str()],
    ));
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(input.join("crop_to_uv.json")).unwrap()).unwrap();
    let (w, h, crop) = rgba(&input.join("crop.png"));
    assert_eq!(
        (meta["width"].as_u64(), meta["height"].as_u64()),
        (Some(w as u64), Some(h as u64))
    );
    let m: Vec<f64> = meta["crop_to_uv"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let c = meta["crop"].as_array().unwrap();
    assert_eq!(m.len(), 6);
    assert!((m[0] - 1.0 / 512.0).abs() < 1e-9 && m[1] == 0.0 && m[3] == 0.0);
    assert!((m[2] - c[0].as_f64().unwrap() / 512.0).abs() < 1e-9);
    assert!((m[5] - c[1].as_f64().unwrap() / 512.0).abs() < 1e-9);
    let (cw, ch, classes) = stdgen::face::files::read_classes(&input.join("classes.png")).unwrap();
    assert_eq!((cw, ch), (w, h));
    for p in 0..(w * h) as usize {
        assert_eq!(crop[4 * p + 3] == 255, classes[p] != 255, "pixel {p}");
    }

    // The classical layers of that crop, from `stdgen face`.
    let layers = dir.join("layers");
    ok(&Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(["face", "--image"])
        .arg(input.join("crop.png"))
        .arg("--classes")
        .arg(input.join("classes.png"))
        .arg("--out")
        .arg(&layers)
        .output()
        .unwrap());
    let same = dir.join("same.glb");
    let err = ok(&generate(
        &same,
        &["--face-layers".as_ref(), layers.as_os_str()],
    ));
    assert!(err.contains("face layers from"), "{err}");
    assert!(
        std::fs::read(&same).unwrap() == std::fs::read(&plain).unwrap(),
        "the decomposition's own layers changed the GLB"
    );

    // An iris moved 3 pixels to the right.
    let moved_dir = dir.join("moved");
    std::fs::create_dir_all(&moved_dir).unwrap();
    for f in ["brow_lash.png", "base_skin.png"] {
        std::fs::copy(layers.join(f), moved_dir.join(f)).unwrap();
    }
    let (iw, ih, iris) = rgba(&layers.join("iris.png"));
    let mut moved = vec![0u8; iris.len()];
    for y in 0..ih as usize {
        for x in 3..iw as usize {
            let (p, q) = (y * iw as usize + x, y * iw as usize + x - 3);
            moved[4 * p..4 * p + 4].copy_from_slice(&iris[4 * q..4 * q + 4]);
        }
    }
    let png = |px: &[u8], w: u32, h: u32| stdgen::face::files::png_rgba8(w, h, px).unwrap();
    std::fs::write(moved_dir.join("iris.png"), png(&moved, iw, ih)).unwrap();
    let moved_glb = dir.join("moved.glb");
    ok(&generate(
        &moved_glb,
        &["--face-layers".as_ref(), moved_dir.as_os_str()],
    ));
    assert!(std::fs::read(&moved_glb).unwrap() != std::fs::read(&plain).unwrap());

    // Refusals: the file and the value named, nothing written.
    std::fs::write(
        moved_dir.join("iris.png"),
        png(&vec![0u8; iris.len()], iw, ih),
    )
    .unwrap();
    let bad = dir.join("bad.glb");
    let o = generate(&bad, &["--face-layers".as_ref(), moved_dir.as_os_str()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && !bad.exists());
    assert!(
        err.contains("--face-layers") && err.contains("iris: no opaque pixel"),
        "{err}"
    );
    std::fs::write(
        moved_dir.join("iris.png"),
        png(&moved[..4 * (iw * (ih - 1)) as usize], iw, ih - 1),
    )
    .unwrap();
    let o = generate(&bad, &["--face-layers".as_ref(), moved_dir.as_os_str()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && !bad.exists());
    assert!(
        err.contains("iris.png") && err.contains(&format!("{iw}x{}", ih - 1)),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
