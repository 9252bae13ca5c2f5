//! `stdgen devices` names each device's type by the header's `STDGEN_DEVICE_TYPE_*` constant, with the
//! value the header gives it (and `stdgen_device_list` reports).

#[test]
fn devices_prints_the_header_device_type_names() {
    let header =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/include/stdgen.h")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .arg("devices")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let mut seen = 0;
    for line in text.lines().filter(|l| l.contains("STDGEN_DEVICE_TYPE_")) {
        let start = line.find("STDGEN_DEVICE_TYPE_").unwrap();
        let rest = &line[start..];
        let name = rest.split(' ').next().unwrap();
        let value: String = rest[name.len()..]
            .trim_start_matches(" = ")
            .chars()
            .take_while(|c| c.is_ascii_digit())
            .collect();
        assert!(
            header.contains(&format!("#define {name} {value}\n")),
            "`{line}`: the header has no `#define {name} {value}`"
        );
        seen += 1;
    }
    assert!(seen > 0, "no device line names its type constant:\n{text}");
}
