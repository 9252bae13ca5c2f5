//! Every export of the C ABI runs its whole body inside the one boundary (`boundary` / `boundary_value` in
//! src/ffi/mod.rs: panics caught, NULLs refused, the last-error message set), destroy functions included.
//! A new `extern "C"` function whose body does anything before entering it fails this test.

/// `(file, function, first statement of the body)` for every `extern "C" fn stdgen_*` under src/ffi.
fn exports() -> Vec<(String, String, String)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/src/ffi");
    let mut found = Vec::new();
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "rs"))
        .collect();
    files.sort();
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let file = path.file_name().unwrap().to_string_lossy().to_string();
        let mut rest = text.as_str();
        while let Some(i) = rest.find("extern \"C\" fn stdgen_") {
            let after = &rest[i + "extern \"C\" fn ".len()..];
            let name: String = after
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            let body = &after[after.find('{').unwrap() + 1..];
            let first = body
                .trim_start()
                .lines()
                .next()
                .unwrap_or("")
                .trim()
                .to_string();
            found.push((file.clone(), name, first));
            rest = body;
        }
    }
    found
}

#[test]
fn every_export_runs_inside_the_boundary() {
    let all = exports();
    assert!(all.len() >= 20, "found only {} exports: {all:?}", all.len());
    let names: Vec<&str> = all.iter().map(|(_, n, _)| n.as_str()).collect();
    for destroy in [
        "stdgen_context_destroy",
        "stdgen_model_destroy",
        "stdgen_result_destroy",
        "stdgen_job_destroy",
    ] {
        assert!(names.contains(&destroy), "{destroy} not found in src/ffi");
    }
    let bad: Vec<String> = all
        .iter()
        .filter(|(_, _, first)| {
            !(first.starts_with("boundary(|| {")
                || first.starts_with("let _ = boundary(|| {")
                || first.starts_with("boundary_value("))
        })
        .map(|(f, n, first)| format!("src/ffi/{f}: {n} starts with `{first}`"))
        .collect();
    assert!(
        bad.is_empty(),
        "exports whose body does not start in the boundary:\n{}",
        bad.join("\n")
    );
}
