//! Every tensor of the golden case is checked by some test: the one list of which test covers which golden
//! tensor ([`COVERAGE`]), checked against `tests/data/golden/slrm_tiny/case.safetensors` and its README.
//!
//! A tensor is either *compared* (our value against the golden one, with the test's stated bound) or an
//! *input* the comparisons start from (`images`, `points`, `points_weight_groups`: data the original was
//! given, not something it computed). A new golden tensor, or a stale entry, fails here.

mod support;

use safetensors::SafeTensors;
use std::collections::{BTreeMap, BTreeSet};
use support::{forward_names, golden_path, tiny_config};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Compared,
    Input,
}

/// Golden tensors (a name, or a pattern with `*`), what happens to them, a string each named test file
/// contains where it reads them, and the tests (`<file in tests/>::<test fn>`). A name listed literally
/// takes precedence over patterns that also match it.
struct Cover {
    tensors: &'static str,
    role: Role,
    needle: &'static str,
    tests: &'static [&'static str],
}

use Role::{Compared, Input};

const FORWARD: &[&str] = &[
    "slrm_cpu_golden::forward_intermediates_match_golden",
    "slrm_gpu_golden::gpu_forward_intermediates_match_golden",
    "model_e2e::trace_writes_the_reference_names_and_matches_the_golden_run",
];
const DECODER_GRID: &[&str] = &[
    "slrm_cpu_golden::decoder_on_grid_matches_golden",
    "slrm_gpu_golden::gpu_field_matches_golden_at_points_and_grid",
    "model_e2e::trace_writes_the_reference_names_and_matches_the_golden_run",
];
const LEVEL_MESHES: &[&str] = &[
    "golden_grid_cpu::flexicubes_matches_golden_every_level",
    "golden_grid_gpu::gpu_flexicubes_matches_golden_every_level",
    "slrm_cpu_golden::meshes_from_weights_match_golden_every_level",
    "slrm_cpu_golden::cpu_extraction_of_the_network_field_matches_golden_meshes_and_colours",
    "slrm_gpu_golden::gpu_meshes_from_images_match_golden_every_level",
    "slrm_gpu_golden::gpu_field_on_golden_planes_extracts_golden_meshes_and_colours",
    "model_e2e::trace_writes_the_reference_names_and_matches_the_golden_run",
];
const FORCED_MESHES: &[&str] = &[
    "golden_grid_cpu::flexicubes_matches_golden_forced_empty_fix",
    "golden_grid_gpu::gpu_flexicubes_matches_golden_forced_empty_fix",
    "slrm_cpu_golden::cpu_extraction_of_the_network_field_matches_golden_meshes_and_colours",
    "slrm_gpu_golden::gpu_field_on_golden_planes_extracts_golden_meshes_and_colours",
];
const VERTEX_VALUES: &[&str] = &[
    "slrm_cpu_golden::decoder_at_golden_mesh_vertices_matches_golden",
    "slrm_cpu_golden::cpu_extraction_of_the_network_field_matches_golden_meshes_and_colours",
    "slrm_gpu_golden::gpu_field_on_golden_planes_extracts_golden_meshes_and_colours",
];
const VERTEX_SEMANTICS: &[&str] = &[
    "slrm_cpu_golden::decoder_at_golden_mesh_vertices_matches_golden",
    "slrm_gpu_golden::gpu_field_on_golden_planes_extracts_golden_meshes_and_colours",
];

const COVERAGE: &[Cover] = &[
    // Inputs.
    Cover {
        tensors: "images",
        role: Input,
        needle: "\"images\"",
        tests: FORWARD,
    },
    Cover {
        tensors: "points",
        role: Input,
        needle: "\"points\"",
        tests: &["slrm_cpu_golden::decoder_at_points_matches_golden"],
    },
    Cover {
        tensors: "points_weight_groups",
        role: Input,
        needle: "\"points_weight_groups\"",
        tests: &["slrm_cpu_golden::decoder_at_points_matches_golden"],
    },
    // The network: cameras, encoder, transformer, planes (the names come from `support::forward_names`,
    // checked below to be exactly the golden ones).
    Cover {
        tensors: "cameras",
        role: Compared,
        needle: "\"cameras\"",
        tests: &["slrm_cpu_golden::built_in_cameras_equal_golden_bit_exactly"],
    },
    Cover {
        tensors: "enc_*",
        role: Compared,
        needle: "forward_names",
        tests: FORWARD,
    },
    Cover {
        tensors: "tr_*",
        role: Compared,
        needle: "forward_names",
        tests: FORWARD,
    },
    Cover {
        tensors: "planes",
        role: Compared,
        needle: "forward_names",
        tests: FORWARD,
    },
    // The decoder at the golden points.
    Cover {
        tensors: "points_*",
        role: Compared,
        needle: "\"points_",
        tests: &["slrm_cpu_golden::decoder_at_points_matches_golden"],
    },
    // The grid stage.
    Cover {
        tensors: "grid_verts",
        role: Compared,
        needle: "\"grid_verts\"",
        tests: &["golden_grid_cpu::grid_vertices_equal_golden_exactly"],
    },
    Cover {
        tensors: "grid_cubes",
        role: Compared,
        needle: "\"grid_cubes\"",
        tests: &["slrm_cpu_golden::decoder_on_grid_matches_golden"],
    },
    Cover {
        tensors: "grid_decoder_input",
        role: Compared,
        needle: "\"grid_decoder_input\"",
        tests: &["slrm_cpu_golden::decoder_on_grid_matches_golden"],
    },
    Cover {
        tensors: "grid_weight_input",
        role: Compared,
        needle: "\"grid_weight_input\"",
        tests: &["slrm_cpu_golden::decoder_on_grid_matches_golden"],
    },
    Cover {
        tensors: "grid_semantic_logits",
        role: Compared,
        needle: "\"grid_semantic_logits\"",
        tests: &["slrm_cpu_golden::decoder_on_grid_matches_golden"],
    },
    Cover {
        tensors: "grid_deformation_raw",
        role: Compared,
        needle: "\"grid_deformation_raw\"",
        tests: &["slrm_cpu_golden::decoder_on_grid_matches_golden"],
    },
    Cover {
        tensors: "grid_sdf_raw",
        role: Compared,
        needle: "\"grid_sdf_raw\"",
        tests: DECODER_GRID,
    },
    Cover {
        tensors: "grid_semantics",
        role: Compared,
        needle: "\"grid_semantics\"",
        tests: DECODER_GRID,
    },
    Cover {
        tensors: "grid_deformation",
        role: Compared,
        needle: "\"grid_deformation\"",
        tests: DECODER_GRID,
    },
    Cover {
        tensors: "grid_weight",
        role: Compared,
        needle: "\"grid_weight\"",
        tests: DECODER_GRID,
    },
    Cover {
        tensors: "grid_v_deformed",
        role: Compared,
        needle: "\"grid_v_deformed\"",
        tests: &["slrm_cpu_golden::meshes_from_weights_match_golden_every_level"],
    },
    Cover {
        tensors: "grid_center_indices",
        role: Compared,
        needle: "\"grid_center_indices\"",
        tests: &["golden_grid_cpu::empty_fix_centre_and_boundary_equal_golden_indices"],
    },
    Cover {
        tensors: "grid_boundary_indices",
        role: Compared,
        needle: "\"grid_boundary_indices\"",
        tests: &["golden_grid_cpu::empty_fix_centre_and_boundary_equal_golden_indices"],
    },
    // Per level: sdf, empty-shape flag, mesh, output frame, per-vertex values.
    Cover {
        tensors: "flexi_level*_sdf",
        role: Compared,
        needle: "flexi_level{l}_sdf",
        tests: &["golden_grid_cpu::layer_sdf_equals_golden_bit_exactly"],
    },
    Cover {
        tensors: "flexi_level*_empty_fix_triggered",
        role: Compared,
        needle: "_empty_fix_triggered",
        tests: &[
            "golden_grid_cpu::layer_sdf_equals_golden_bit_exactly",
            "golden_grid_gpu::gpu_flexicubes_matches_golden_every_level",
            "slrm_gpu_golden::gpu_meshes_from_images_match_golden_every_level",
            "model_e2e::trace_writes_the_reference_names_and_matches_the_golden_run",
        ],
    },
    Cover {
        tensors: "flexi_level*_mesh_vertices",
        role: Compared,
        needle: "golden_mesh",
        tests: LEVEL_MESHES,
    },
    Cover {
        tensors: "flexi_level*_mesh_faces",
        role: Compared,
        needle: "golden_mesh",
        tests: LEVEL_MESHES,
    },
    Cover {
        tensors: "*_level*_mesh_vertices_yzx",
        role: Compared,
        needle: "_mesh_vertices_yzx",
        tests: &[
            "slrm_cpu_golden::decoder_at_golden_mesh_vertices_matches_golden",
            "model_e2e::converted_checkpoint_reproduces_the_golden_meshes",
        ],
    },
    Cover {
        tensors: "*_level*_vertex_rgb",
        role: Compared,
        needle: "_vertex_rgb",
        tests: VERTEX_VALUES,
    },
    Cover {
        tensors: "*_level*_vertex_colors_u8",
        role: Compared,
        needle: "_vertex_colors_u8",
        tests: VERTEX_VALUES,
    },
    Cover {
        tensors: "*_level*_vertex_semantic",
        role: Compared,
        needle: "_vertex_semantic",
        tests: VERTEX_SEMANTICS,
    },
    // The forced empty-shape cases (net_sdf bias +-100).
    Cover {
        tensors: "fix*_level0_sdf",
        role: Compared,
        needle: "_level0_sdf",
        tests: &["golden_grid_cpu::empty_fix_reproduces_forced_cases"],
    },
    Cover {
        tensors: "fix*_level0_empty_fix_triggered",
        role: Compared,
        needle: "_empty_fix_triggered",
        tests: &[
            "golden_grid_cpu::empty_fix_reproduces_forced_cases",
            "slrm_cpu_golden::cpu_extraction_of_the_network_field_matches_golden_meshes_and_colours",
        ],
    },
    Cover {
        tensors: "fix*_level0_mesh_vertices",
        role: Compared,
        needle: "golden_mesh",
        tests: FORCED_MESHES,
    },
    Cover {
        tensors: "fix*_level0_mesh_faces",
        role: Compared,
        needle: "golden_mesh",
        tests: FORCED_MESHES,
    },
];

/// `*` matches any (possibly empty) run of characters.
fn glob(pattern: &str, name: &str) -> bool {
    match pattern.split_once('*') {
        None => pattern == name,
        Some((head, rest)) => {
            let Some(tail) = name.strip_prefix(head) else {
                return false;
            };
            (0..=tail.len()).any(|i| tail.is_char_boundary(i) && glob(rest, &tail[i..]))
        }
    }
}

/// The entries covering `name`: the literal one if there is one, else every matching pattern.
fn covers(name: &str) -> Vec<&'static Cover> {
    if let Some(c) = COVERAGE.iter().find(|c| c.tensors == name) {
        return vec![c];
    }
    COVERAGE
        .iter()
        .filter(|c| c.tensors.contains('*') && glob(c.tensors, name))
        .collect()
}

/// (name, shape, dtype) of every tensor of the golden case.
fn golden_tensors() -> BTreeMap<String, (Vec<usize>, String)> {
    let bytes = std::fs::read(golden_path("slrm_tiny/case.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(n, t)| {
            let dtype = format!("{:?}", t.dtype()).to_lowercase();
            (n, (t.shape().to_vec(), dtype))
        })
        .collect()
}

#[test]
fn every_golden_tensor_is_compared_by_a_test() {
    let tensors = golden_tensors();
    let mut uncovered = Vec::new();
    let (mut compared, mut inputs) = (0, 0);
    for name in tensors.keys() {
        let c = covers(name);
        if c.is_empty() {
            uncovered.push(name.clone());
        } else if c.iter().any(|c| c.role == Compared) {
            compared += 1;
        } else {
            inputs += 1;
        }
    }
    println!(
        "{} golden tensors: {compared} compared, {inputs} inputs",
        tensors.len()
    );
    assert!(
        uncovered.is_empty(),
        "golden tensors no test compares (add the comparison and its entry in COVERAGE): {uncovered:?}"
    );
    for c in COVERAGE {
        let n = tensors
            .keys()
            .filter(|n| covers(n).iter().any(|x| std::ptr::eq(*x, c)))
            .count();
        assert!(
            n > 0,
            "COVERAGE entry '{}' covers no golden tensor",
            c.tensors
        );
        assert!(!c.tests.is_empty(), "'{}': no test", c.tensors);
    }
}

#[test]
fn every_named_test_exists_and_reads_its_tensors() {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut sources: BTreeMap<&str, String> = BTreeMap::new();
    for c in COVERAGE {
        for t in c.tests {
            let (file, func) = t.split_once("::").expect("<file>::<test fn>");
            let src = sources.entry(file).or_insert_with(|| {
                std::fs::read_to_string(format!("{root}/tests/{file}.rs"))
                    .unwrap_or_else(|e| panic!("{t}: tests/{file}.rs: {e}"))
            });
            let at = src
                .find(&format!("fn {func}()"))
                .unwrap_or_else(|| panic!("{t}: no fn {func}() in tests/{file}.rs"));
            // The attribute may be followed by doc comments; it is within the lines just above.
            let above: Vec<&str> = src[..at].lines().rev().take(12).collect();
            let is_test = above
                .iter()
                .take_while(|l| {
                    l.trim().starts_with("#[") || l.trim().starts_with("///") || l.trim().is_empty()
                })
                .any(|l| l.trim() == "#[test]");
            assert!(is_test, "{t} is not a #[test]");
            assert!(
                src.contains(c.needle),
                "{t} is listed for '{}' but tests/{file}.rs never mentions {}",
                c.tensors,
                c.needle
            );
        }
    }
}

#[test]
fn forward_names_are_exactly_the_golden_network_tensors() {
    let golden: BTreeSet<String> = golden_tensors()
        .into_keys()
        .filter(|n| n.starts_with("enc_") || n.starts_with("tr_") || n == "planes")
        .collect();
    let ours: BTreeSet<String> = forward_names(&tiny_config()).into_iter().collect();
    assert_eq!(ours, golden);
}

/// The README's tensor table names exactly the tensors of the file, with their shapes and dtypes, so the
/// conventions it states are those of the data the tests read.
#[test]
fn readme_lists_every_golden_tensor() {
    let readme = std::fs::read_to_string(golden_path("slrm_tiny/README.md")).unwrap();
    let mut listed: BTreeMap<String, (Vec<usize>, String)> = BTreeMap::new();
    for line in readme.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() < 5 || !cells[1].starts_with('`') {
            continue;
        }
        let name = cells[1].trim_matches('`').to_string();
        let shape: Vec<usize> = cells[2]
            .trim_matches(['[', ']'])
            .split(',')
            .map(|d| d.trim().parse().unwrap())
            .collect();
        let dtype = match cells[3] {
            "float32" => "f32",
            "int64" => "i64",
            "int32" => "i32",
            "uint8" => "u8",
            d => panic!("{name}: dtype {d}"),
        };
        assert!(
            listed.insert(name.clone(), (shape, dtype.into())).is_none(),
            "{name} listed twice"
        );
    }
    assert_eq!(listed, golden_tensors());
}
