//! The gaze shader snippets (snippets/gaze/): the GLSL one parses and validates with naga's GLSL front
//! end as a fragment shader; the HLSL and Godot ones carry the same shared gaze functions (checked
//! token for token against the GLSL block after mapping HLSL's vector type names), and their entry points
//! sample the four layers the decomposition writes.

const GLSL: &str = include_str!("../snippets/gaze/gaze.glsl");
const HLSL: &str = include_str!("../snippets/gaze/gaze.hlsl");
const GODOT: &str = include_str!("../snippets/gaze/gaze.gdshader");

/// The shared block between the BEGIN/END markers, minus its first line (which names the other files).
fn shared(src: &str) -> String {
    let a = src.find("// BEGIN stdgen_gaze").expect("BEGIN marker");
    let b = src.find("// END stdgen_gaze").expect("END marker");
    let block = &src[a..b];
    block[block.find('\n').unwrap() + 1..].to_string()
}

#[test]
fn face_layers_snippets_glsl_validates_with_naga() {
    let mut frontend = naga::front::glsl::Frontend::default();
    let opts = naga::front::glsl::Options::from(naga::ShaderStage::Fragment);
    let module = frontend
        .parse(&opts, GLSL)
        .unwrap_or_else(|e| panic!("gaze.glsl does not parse: {}", e.emit_to_string(GLSL)));
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("gaze.glsl does not validate: {}", e.emit_to_string(GLSL)));
    let _ = info;
    for f in ["stdgen_range_map", "stdgen_gaze_offset", "stdgen_iris_uv"] {
        assert!(
            module
                .functions
                .iter()
                .any(|(_, fun)| fun.name.as_deref() == Some(f)),
            "{f} missing"
        );
    }
    assert_eq!(module.entry_points.len(), 1);
}

#[test]
fn face_layers_snippets_share_the_gaze_functions() {
    let glsl = shared(GLSL);
    assert!(glsl.contains("stdgen_gaze_offset") && glsl.len() > 200);
    let hlsl = shared(HLSL)
        .replace("float2", "vec2")
        .replace("float4", "vec4");
    assert_eq!(
        hlsl, glsl,
        "gaze.hlsl's shared block differs from gaze.glsl's"
    );
    assert_eq!(
        shared(GODOT),
        glsl,
        "gaze.gdshader's shared block differs from gaze.glsl's"
    );
    assert!(
        GODOT.starts_with("//")
            && GODOT.contains("shader_type spatial;")
            && GODOT.contains("void fragment()")
    );
    assert!(HLSL.contains(": SV_Target") && HLSL.contains("cbuffer Gaze"));
    // Balanced braces and parentheses (a parse-level check where no compiler is at hand).
    for (name, src) in [("gaze.hlsl", HLSL), ("gaze.gdshader", GODOT)] {
        for (o, c) in [('{', '}'), ('(', ')')] {
            assert_eq!(
                src.matches(o).count(),
                src.matches(c).count(),
                "{name}: unbalanced {o}{c}"
            );
        }
        for layer in ["base_skin", "iris", "brow_lash", "eye_mask"] {
            assert!(src.contains(layer), "{name} does not sample {layer}");
        }
        assert!(
            src.contains("stdgen_gaze_offset(yaw_pitch_deg.x, yaw_pitch_deg.y"),
            "{name}"
        );
    }
}
