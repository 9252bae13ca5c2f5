//! include/stdgen.h must be what cbindgen generates from src/ffi (CI fails on a stale header).
//! `STDGEN_BLESS=1 cargo test --test header` rewrites it.

#[test]
fn header_is_up_to_date() {
    let root = env!("CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(format!("{root}/cbindgen.toml")).unwrap();
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_crate(root)
        .with_config(config)
        .generate()
        .expect("cbindgen failed")
        .write(&mut out);
    let generated = String::from_utf8(out).unwrap();
    let path = format!("{root}/include/stdgen.h");
    if std::env::var("STDGEN_BLESS").is_ok_and(|v| v == "1") {
        std::fs::write(&path, &generated).unwrap();
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "include/stdgen.h is stale: run `STDGEN_BLESS=1 cargo test --test header` and commit the result"
    );
}

/// Every function of the header documents the statuses it returns ("Statuses: ..." or "Returns no status")
/// and its thread rule (a sentence about threads).
#[test]
fn every_function_lists_its_statuses_and_thread_rule() {
    let header =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/include/stdgen.h")).unwrap();
    let lines: Vec<&str> = header.lines().collect();
    let mut checked = 0;
    let mut problems = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        if !line.starts_with("STDGEN_API") {
            continue;
        }
        // The declaration's name: on this line, or the next when cbindgen put the prefix alone.
        let decl = if line.trim() == "STDGEN_API" {
            lines[i + 1]
        } else {
            line
        };
        let name: String = decl[..decl.find('(').unwrap()]
            .rsplit(|c: char| !(c.is_alphanumeric() || c == '_'))
            .next()
            .unwrap()
            .to_string();
        let doc: Vec<&str> = lines[..i]
            .iter()
            .rev()
            .take_while(|l| l.starts_with("//"))
            .copied()
            .collect();
        let doc = doc.join(" ");
        if !(doc.contains("Statuses: OK") || doc.contains("Returns no status")) {
            problems.push(format!(
                "{name}: no `Statuses: OK, ...` or `Returns no status`"
            ));
        }
        if !doc.to_lowercase().contains("thread") {
            problems.push(format!("{name}: no thread rule"));
        }
        checked += 1;
    }
    assert!(checked >= 20, "found only {checked} functions");
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
