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
