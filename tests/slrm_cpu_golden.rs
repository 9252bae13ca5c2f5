//! The CPU reference graph of the S-LRM against the reference run in `golden/slrm_tiny`: every recorded
//! intermediate, the decoder outputs at the golden points and grid, and the five per-level meshes.

mod support;

use stdgen::extract::cpu::dense_flexicubes::{self as flexicubes, DenseLattice};
use stdgen::extract::cpu::dense_layer_sdf::layer_sdf;
use stdgen::extract::cpu::graph::extract_cpu;
use stdgen::extract::ExtractOptions;
use stdgen::field::TriplaneField;
use stdgen::field::{Field, FieldSample, N_CUBE_WEIGHTS};
use stdgen::field::{GridSpec, Layer};
use stdgen::mesh::model_to_output;
use stdgen::nn::cameras::{input_cameras_flat, INPUT_CAMERAS};
use stdgen::nn::reference::CpuModel;
use stdgen::nn::{Branch, Trace};
use stdgen::Error;
use support::meshcmp::{
    assert_matches, check_vertex_colours, compare_meshes, golden_mesh, triangles,
};
use support::{
    forward_names, rel_err, tiny_config, tiny_weights, tiny_weights_sdf_shifted, Golden,
    FORCED_CASES,
};

const CASE: &str = "slrm_tiny/case.safetensors";
/// Relative L2 error `||ours - golden||_2 / ||golden||_2` allowed per tensor. Measured on this machine
/// (`--nocapture`): worst 7.1e-7 (`grid_semantics` from the images, end to end), 5.6e-7 for the forward
/// intermediates, 4.5e-7 for the decoder at the golden points; the maintainers' float64 port reached 2e-6
/// and the golden README expects ~1e-6 of drift across CPU/BLAS types. 2e-6: under 3x the worst measured.
const REL_TOL: f64 = 2e-6;
/// Largest |rgb - golden rgb| (clamped to [0, 1], so absolute and relative at once) of the decoder at the
/// golden mesh vertices themselves. Measured worst 2.4e-7 (`flexi_level3`); 1e-6 is 4x that.
const COLOUR_TOL: f32 = 1e-6;
/// The same for the colours of our own extraction, at our vertices (within 1.3e-6 of the golden ones on the
/// golden planes): measured worst 2.2e-6 (`flexi_level2`); 5e-6 is 2.3x that.
const PIPELINE_COLOUR_TOL: f32 = 5e-6;

/// The golden meshes: the five levels, then level 0 of the two forced empty-shape cases.
const MESHES: [&str; 7] = [
    "flexi_level0",
    "flexi_level1",
    "flexi_level2",
    "flexi_level3",
    "flexi_level4",
    "fixpos_level0",
    "fixneg_level0",
];

/// Compares every tensor of `trace` named in `names` with the golden one (shape and relative error).
fn check_all(g: &Golden, trace: &Trace, names: &[String]) {
    let mut worst = (String::new(), 0f64);
    let mut failed = Vec::new();
    for name in names {
        let t = trace
            .get(name)
            .unwrap_or_else(|| panic!("{name}: not recorded"));
        assert_eq!(t.shape, g.shape(name), "{name}: shape");
        let e = rel_err(name, &t.data, &g.f32(name));
        println!("{name:32} {:?} rel err {e:.3e}", t.shape);
        if e > worst.1 {
            worst = (name.clone(), e);
        }
        if e > REL_TOL {
            failed.push(format!("{name} ({e:.3e})"));
        }
    }
    println!("worst: {} {:.3e}", worst.0, worst.1);
    assert!(failed.is_empty(), "over {REL_TOL}: {failed:?}");
}

fn forward(model: &CpuModel, g: &Golden) -> Trace {
    model.forward(&g.f32("images"), &g.f32("cameras")).unwrap()
}

fn golden_field(model: &CpuModel, g: &Golden) -> TriplaneField {
    // The decoder is checked on the golden planes so its error is not the transformer's.
    model.field(g.f32("planes")).unwrap()
}

fn grid() -> GridSpec {
    GridSpec::stdgen([8, 8, 12])
}

#[test]
fn built_in_cameras_equal_golden_bit_exactly() {
    let g = Golden::open(CASE);
    let want = g.f32("cameras");
    let got = input_cameras_flat();
    assert_eq!(got.len(), want.len());
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        assert_eq!(a.to_bits(), b.to_bits(), "camera value {i}: {a} vs {b}");
    }
    assert_eq!(INPUT_CAMERAS.len(), 6);
}

#[test]
fn forward_intermediates_match_golden() {
    let g = Golden::open(CASE);
    let cfg = tiny_config();
    let model = CpuModel::new(&tiny_weights()).unwrap();
    let trace = forward(&model, &g);
    check_all(&g, &trace, &forward_names(&cfg));
}

#[test]
fn forward_refuses_bad_inputs() {
    let g = Golden::open(CASE);
    let model = CpuModel::new(&tiny_weights()).unwrap();
    let img = g.f32("images");
    let cams = g.f32("cameras");
    let invalid = |e: Error, needle: &str| {
        assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
        assert!(e.message().contains(needle), "'{needle}' not named: {e}");
    };
    let n = img.len() - 1;
    invalid(
        model.forward(&img[1..], &cams).unwrap_err(),
        &format!(
            "images hold {n} values, expected 6 x 3 x 64 x 64 = {}",
            n + 1
        ),
    );
    invalid(
        model.forward(&img, &cams[1..]).unwrap_err(),
        "cameras hold 95 values, expected 6 x 16",
    );
    invalid(
        model
            .forward_branch(&img, &cams, Branch::Adapter)
            .unwrap_err(),
        "Branch::Adapter requested but no adapter was loaded",
    );
    let mut bad = img.clone();
    bad[7] = f32::NAN;
    invalid(
        model.forward(&bad, &cams).unwrap_err(),
        "image value 7 is NaN",
    );
    invalid(
        model.field(vec![0.0; 5]).unwrap_err(),
        "planes hold 5 values, expected 3 x 8 x 8 x 8 = 1536",
    );
}

#[test]
fn adapter_equal_to_main_lora_reproduces_planes() {
    // The main file's own LoRA factors used as the "adapter" must give the main branch's planes.
    let g = Golden::open(CASE);
    let w = tiny_weights();
    let model = CpuModel::with_adapter(&w, Some(&w)).unwrap();
    assert!(model.has_adapter());
    let img = g.f32("images");
    let cams = g.f32("cameras");
    let main = model.forward(&img, &cams).unwrap();
    let adapted = model.forward_branch(&img, &cams, Branch::Adapter).unwrap();
    assert_eq!(main.get("planes"), adapted.get("planes"));
}

#[test]
fn decoder_at_points_matches_golden() {
    let g = Golden::open(CASE);
    let model = CpuModel::new(&tiny_weights()).unwrap();
    let field = golden_field(&model, &g);
    let points = g.rows::<3>("points");
    let groups: Vec<[u32; 8]> = g
        .i64("points_weight_groups")
        .chunks_exact(8)
        .map(|c| std::array::from_fn(|k| c[k] as u32))
        .collect();
    let trace = model
        .decode_points(field.planes(), &points, &groups)
        .unwrap();
    let names = [
        "points_sampled_features",
        "points_decoder_input",
        "points_sdf",
        "points_deformation_raw",
        "points_deformation",
        "points_rgb_logits",
        "points_rgb",
        "points_semantic_logits",
        "points_semantic",
        "points_weight",
    ]
    .map(String::from);
    check_all(&g, &trace, &names);
    let e = model
        .decode_points(field.planes(), &points, &[[512; 8]])
        .unwrap_err();
    assert!(
        matches!(e, Error::InvalidArgument(_))
            && e.message()
                .contains("weight group index 512 is not below the 512 points"),
        "{e:?}"
    );

    // The Field interface gives the same values as the named outputs.
    let mut samples = vec![FieldSample::default(); points.len()];
    field.eval_points_cpu(&points, &mut samples);
    let sdf: Vec<f32> = samples.iter().map(|s| s.sdf).collect();
    assert_eq!(sdf, trace.get("points_sdf").unwrap().data);
    let rgb: Vec<f32> = samples.iter().flat_map(|s| s.rgb).collect();
    assert_eq!(rgb, trace.get("points_rgb").unwrap().data);
}

/// Field values on the golden grid: (sdf, semantics, deformation, cube weights).
struct GridValues {
    sdf: Vec<f32>,
    semantics: Vec<[f32; 4]>,
    deformation: Vec<[f32; 3]>,
    weights: Vec<[f32; N_CUBE_WEIGHTS]>,
}

fn eval_grid(field: &TriplaneField, g: &Golden) -> GridValues {
    let spec = grid();
    let verts = g.rows::<3>("grid_verts");
    let mut samples = vec![FieldSample::default(); verts.len()];
    field.eval_points_cpu(&verts, &mut samples);
    // The golden cubes are the formula's cubes; check, so cube_weights_cpu's corner choice is what is tested.
    let cubes_golden = g.i64("grid_cubes");
    for (c, row) in cubes_golden.chunks_exact(8).enumerate() {
        let cc = spec.cube_coord(c as u64);
        for (k, &v) in row.iter().enumerate() {
            assert_eq!(
                v as u64,
                spec.vertex_index(GridSpec::cube_corner(cc, k)),
                "cube {c} corner {k}"
            );
        }
    }
    let cubes: Vec<u32> = (0..spec.n_cubes() as u32).collect();
    let mut weights = vec![[0f32; N_CUBE_WEIGHTS]; cubes.len()];
    field.cube_weights_cpu(&spec, &cubes, &mut weights);
    GridValues {
        sdf: samples.iter().map(|s| s.sdf).collect(),
        semantics: samples.iter().map(|s| s.semantics).collect(),
        deformation: samples.iter().map(|s| s.deformation).collect(),
        weights,
    }
}

fn check_grid(g: &Golden, v: &GridValues) {
    let flat = |x: &[[f32; 3]]| x.iter().flatten().copied().collect::<Vec<f32>>();
    let sem: Vec<f32> = v.semantics.iter().flatten().copied().collect();
    let w: Vec<f32> = v.weights.iter().flatten().copied().collect();
    let mut worst = 0f64;
    for (name, got) in [
        ("grid_sdf_raw", v.sdf.clone()),
        ("grid_semantics", sem),
        ("grid_deformation", flat(&v.deformation)),
        ("grid_weight", w),
    ] {
        let e = rel_err(name, &got, &g.f32(name));
        println!("{name:32} rel err {e:.3e}");
        worst = worst.max(e);
        assert!(e <= REL_TOL, "{name}: rel err {e:.3e}");
    }
    println!("worst grid: {worst:.3e}");
}

#[test]
fn decoder_on_grid_matches_golden() {
    let g = Golden::open(CASE);
    let model = CpuModel::new(&tiny_weights()).unwrap();
    let field = golden_field(&model, &g);
    let spec = grid();
    let verts = g.rows::<3>("grid_verts");
    let mut t = model.decode_points(field.planes(), &verts, &[]).unwrap();
    // The decoder's named outputs at the grid vertices are the golden grid tensors of the same step.
    for (ours, golden) in [
        ("points_decoder_input", "grid_decoder_input"),
        ("points_semantic_logits", "grid_semantic_logits"),
        ("points_deformation_raw", "grid_deformation_raw"),
    ] {
        let got = t.take(ours).unwrap();
        let mut shape = got.shape.clone();
        shape[1] = verts.len();
        assert_eq!(got.shape, g.shape(golden), "{golden}: shape");
        let e = rel_err(golden, &got.data, &g.f32(golden));
        println!("{golden:32} rel err {e:.3e}");
        assert!(e <= REL_TOL, "{golden}: rel err {e:.3e}");
    }
    let cubes: Vec<u32> = (0..spec.n_cubes() as u32).collect();
    let wi = model.cube_weight_input(field.planes(), &spec, &cubes);
    let e = rel_err("grid_weight_input", &wi, &g.f32("grid_weight_input"));
    println!("{:32} rel err {e:.3e}", "grid_weight_input");
    assert!(e <= REL_TOL);
    check_grid(&g, &eval_grid(&field, &g));
}

#[test]
fn meshes_from_weights_match_golden_every_level() {
    // End to end: images + cameras -> planes -> field on the grid -> layer sdf -> FlexiCubes.
    let g = Golden::open(CASE);
    let model = CpuModel::new(&tiny_weights()).unwrap();
    let mut trace = forward(&model, &g);
    let planes = trace.take("planes").unwrap().data;
    let field = model.field(planes).unwrap();
    let v = eval_grid(&field, &g);
    check_grid(&g, &v);
    let spec = grid();
    let verts = g.rows::<3>("grid_verts");
    assert_eq!(verts.len(), v.deformation.len());
    let deformed: Vec<[f32; 3]> = verts
        .iter()
        .zip(&v.deformation)
        .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
        .collect();
    let golden_deformed = g.rows::<3>("grid_v_deformed");
    let flat = |x: &[[f32; 3]]| x.iter().flatten().copied().collect::<Vec<f32>>();
    let e = rel_err("grid_v_deformed", &flat(&deformed), &flat(&golden_deformed));
    let max_abs = max_abs_diff(&flat(&deformed), &flat(&golden_deformed));
    println!(
        "{:32} rel err {e:.3e}, max abs {max_abs:.3e}",
        "grid_v_deformed"
    );
    assert!(e <= REL_TOL, "grid_v_deformed: rel err {e:.3e}");
    // The positions are the exact lattice plus a deformation of at most 1/48: beyond the deformation's own
    // error only the rounding of the sum at |x| <= 1.05 (half an ulp, 6e-8) remains. Measured: see above.
    assert!(
        max_abs <= DEFORMED_TOL,
        "grid_v_deformed: max abs {max_abs:.3e}"
    );
    assert_eq!(Layer::ALL.len(), 5);
    for layer in Layer::ALL {
        let l = layer.level();
        let ls = layer_sdf(&spec, &v.sdf, &v.semantics, layer).unwrap();
        let lat = DenseLattice::new(spec, &deformed, &ls.sdf, Some(&v.weights)).unwrap();
        let mesh = flexicubes::extract(&lat);
        let (gv, gf) = golden_mesh(&g, &format!("flexi_level{l}"));
        let cmp = compare_meshes(&mesh.vertices, &mesh.faces, &gv, &gf);
        assert_matches(&format!("level {l}"), &cmp);
    }
}

/// Largest |a - b|.
fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The golden `[Nv, 3]` colour bytes reordered to the mesh's vertices.
fn golden_bytes(c: &support::meshcmp::Comparison, bytes: &[u8]) -> Vec<u8> {
    let rows: Vec<[u8; 3]> = bytes.chunks_exact(3).map(|b| [b[0], b[1], b[2]]).collect();
    c.golden_rows(&rows).concat()
}

/// Largest |deformed vertex - golden| per coordinate.
const DEFORMED_TOL: f32 = 2.4e-7;

/// The golden per-vertex rgb and semantics are the decoder's outputs at the golden mesh vertices (the forced
/// cases' sdf bias reaches neither the rgb nor the semantic head), and the saved vertices are the model-frame
/// ones with their axes permuted as [`model_to_output`] does.
#[test]
fn decoder_at_golden_mesh_vertices_matches_golden() {
    let g = Golden::open(CASE);
    let model = CpuModel::new(&tiny_weights()).unwrap();
    let field = golden_field(&model, &g);
    let mut worst = 0f64;
    for prefix in MESHES {
        let verts = g.rows::<3>(&format!("{prefix}_mesh_vertices"));
        let yzx = g.rows::<3>(&format!("{prefix}_mesh_vertices_yzx"));
        assert_eq!(yzx.len(), verts.len(), "{prefix}: yzx vertex count");
        for (v, (p, q)) in verts.iter().zip(&yzx).enumerate() {
            assert_eq!(
                model_to_output(*p).map(f32::to_bits),
                q.map(f32::to_bits),
                "{prefix}: vertex {v} in the output frame"
            );
        }
        let mut s = vec![FieldSample::default(); verts.len()];
        field.eval_points_cpu(&verts, &mut s);
        let rgb: Vec<[f32; 3]> = s.iter().map(|s| s.rgb).collect();
        let sem: Vec<f32> = s.iter().flat_map(|s| s.semantics).collect();
        let golden_rgb = g.rows::<3>(&format!("{prefix}_vertex_rgb"));
        let flat_rgb: Vec<f32> = rgb.iter().flatten().copied().collect();
        for (suffix, got) in [("_vertex_rgb", &flat_rgb), ("_vertex_semantic", &sem)] {
            let name = format!("{prefix}{suffix}");
            assert_eq!(got.len(), g.f32(&name).len(), "{name}: length");
            let e = rel_err(&name, got, &g.f32(&name));
            println!("{name:32} rel err {e:.3e}");
            assert!(e <= REL_TOL, "{name}: rel err {e:.3e}");
            worst = worst.max(e);
        }
        check_vertex_colours(
            &format!("{prefix}_vertex_colors_u8"),
            &rgb,
            &golden_rgb,
            &g.u8(&format!("{prefix}_vertex_colors_u8")),
            COLOUR_TOL,
        );
    }
    println!("worst: {worst:.3e}");
}

/// The CPU port of the whole extraction graph (`extract_cpu`: layer sdf, empty-shape fix, FlexiCubes,
/// colours) on the network's field: every golden level from the golden planes, and the forced empty-shape
/// cases from a network whose net_sdf bias is shifted by +-100 as the reference's was. Meshes, empty flags
/// and vertex colours against the original's.
#[test]
fn cpu_extraction_of_the_network_field_matches_golden_meshes_and_colours() {
    let g = Golden::open(CASE);
    let mut opts = ExtractOptions::new(grid());
    opts.layers = Layer::ALL.to_vec();
    opts.coarse_to_fine = false;
    opts.reference_empty_fix = true;
    let model = CpuModel::new(&tiny_weights()).unwrap();
    let ex = extract_cpu(&golden_field(&model, &g), &opts).unwrap();
    assert_eq!(ex.layers.len(), Layer::ALL.len(), "one mesh per level");
    let mut cases: Vec<(String, stdgen::extract::LayerMesh)> = ex
        .layers
        .into_iter()
        .map(|l| (format!("flexi_level{}", l.layer.level()), l))
        .collect();
    for (prefix, shift) in FORCED_CASES {
        let shifted = CpuModel::new(&tiny_weights_sdf_shifted(shift)).unwrap();
        opts.layers = vec![Layer::Whole];
        let mut ex = extract_cpu(&golden_field(&shifted, &g), &opts).unwrap();
        assert_eq!(ex.layers.len(), 1);
        cases.push((format!("{prefix}_level0"), ex.layers.remove(0)));
    }
    assert_eq!(cases.len(), MESHES.len());
    for ((prefix, l), want) in cases.iter().zip(MESHES) {
        assert_eq!(prefix, want);
        let trig = g.i32(&format!("{prefix}_empty_fix_triggered"))[0] != 0;
        assert_eq!(l.empty, trig, "{prefix}: empty-shape fix flag");
        let (gv, gf) = golden_mesh(&g, prefix);
        let c = compare_meshes(&l.mesh.positions, &triangles(&l.mesh.indices), &gv, &gf);
        assert_matches(&format!("cpu pipeline {prefix}"), &c);
        assert_eq!(l.mesh.colors.len(), l.mesh.positions.len());
        assert!(l.mesh.colors.iter().all(|c| c[3] == 1.0), "{prefix}: alpha");
        let rgb: Vec<[f32; 3]> = l.mesh.colors.iter().map(|c| [c[0], c[1], c[2]]).collect();
        check_vertex_colours(
            &format!("cpu pipeline {prefix} colours"),
            &rgb,
            &c.golden_rows(&g.rows::<3>(&format!("{prefix}_vertex_rgb"))),
            &golden_bytes(&c, &g.u8(&format!("{prefix}_vertex_colors_u8"))),
            PIPELINE_COLOUR_TOL,
        );
    }
}
