//! Every `shaders/*.wgsl` parses with naga's WGSL front end and passes its validator.

use std::path::Path;

#[test]
fn every_shader_parses_and_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut checked = 0;
    let mut entries: Vec<_> = std::fs::read_dir(&dir)
        .expect("shaders/ exists")
        .map(|e| e.expect("readable dir entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "wgsl"))
        .collect();
    entries.sort();
    for path in entries {
        let src = std::fs::read_to_string(&path).expect("readable shader");
        let module = match naga::front::wgsl::parse_str(&src) {
            Ok(m) => m,
            Err(e) => panic!(
                "{}",
                e.emit_to_string_with_path(&src, &path.display().to_string())
            ),
        };
        let mut validator = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        );
        if let Err(e) = validator.validate(&module) {
            panic!(
                "{}",
                e.emit_to_string_with_path(&src, &path.display().to_string())
            );
        }
        checked += 1;
    }
    assert!(checked > 0, "no shaders found in {}", dir.display());
}

#[test]
fn reference_character_sample_is_48_bytes() {
    let src = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders/reference_character.wgsl"),
    )
    .expect("readable shader");
    let module = naga::front::wgsl::parse_str(&src).expect("parses");
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).expect("layout");
    let (handle, _) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some("Sample"))
        .expect("struct Sample");
    assert_eq!(layouter[handle].size, 48);
    assert_eq!(
        layouter[handle].size as usize,
        std::mem::size_of::<stdgen::field::FieldSample>()
    );
    // The entry point is `main` with 64 invocations per workgroup.
    let ep = module
        .entry_points
        .iter()
        .find(|e| e.name == "main")
        .expect("entry point main");
    assert_eq!(ep.workgroup_size, [64, 1, 1]);
}
