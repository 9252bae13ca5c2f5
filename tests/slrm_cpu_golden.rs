//! The CPU reference graph of the S-LRM against the reference run in `golden/slrm_tiny`: every recorded
//! intermediate, the decoder outputs at the golden points and grid, and the five per-level meshes.

mod support;

use stdgen::extract::cpu::dense_flexicubes::{self as flexicubes, DenseLattice};
use stdgen::extract::cpu::dense_layer_sdf::layer_sdf;
use stdgen::field::TriplaneField;
use stdgen::field::{Field, FieldSample, N_CUBE_WEIGHTS};
use stdgen::field::{GridSpec, Layer};
use stdgen::nn::cameras::{input_cameras_flat, INPUT_CAMERAS};
use stdgen::nn::reference::CpuModel;
use stdgen::nn::{Branch, Trace};
use support::meshcmp::{assert_matches, compare_meshes, golden_mesh};
use support::{forward_names, rel_err, tiny_config, tiny_weights, Golden};

const CASE: &str = "slrm_tiny/case.safetensors";
/// Relative L2 error allowed per tensor (the maintainers' float64 port reached 2e-6).
const REL_TOL: f64 = 1e-4;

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
    let e = model.forward(&img[1..], &cams).unwrap_err();
    assert!(e.message().contains("images"), "{e}");
    let e = model.forward(&img, &cams[1..]).unwrap_err();
    assert!(e.message().contains("cameras"), "{e}");
    let e = model
        .forward_branch(&img, &cams, Branch::Adapter)
        .unwrap_err();
    assert!(e.message().contains("adapter"), "{e}");
    let mut bad = img.clone();
    bad[7] = f32::NAN;
    assert!(model.forward(&bad, &cams).is_err());
    assert!(model.field(vec![0.0; 5]).is_err());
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
    assert!(model
        .decode_points(field.planes(), &points, &[[512; 8]])
        .is_err());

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
    let got = model
        .decode_points(field.planes(), &verts, &[])
        .unwrap()
        .take("points_decoder_input")
        .unwrap()
        .data;
    let e = rel_err("grid_decoder_input", &got, &g.f32("grid_decoder_input"));
    println!("{:32} rel err {e:.3e}", "grid_decoder_input");
    assert!(e <= REL_TOL);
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
    let deformed: Vec<[f32; 3]> = verts
        .iter()
        .zip(&v.deformation)
        .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
        .collect();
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
