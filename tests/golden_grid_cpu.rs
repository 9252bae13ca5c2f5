//! The CPU grid stage (lattice, layer sdf, FlexiCubes) against the reference run in `golden/slrm_tiny`.

mod support;

use stdgen::extract::cpu::dense_flexicubes::{
    self as flexicubes, DenseLattice, FlexiMesh, GammaRule,
};
use stdgen::extract::cpu::dense_layer_sdf::layer_sdf;
use stdgen::extract::dmc_table::{AmbiguityRule, DmcTable};
use stdgen::field::{Field, FieldSample, GridField};
use stdgen::field::{GridSpec, Layer};
use support::meshcmp::{assert_matches, compare_meshes, golden_mesh, Comparison, VERTEX_TOL};
use support::Golden;

const CASE: &str = "slrm_tiny/case.safetensors";

fn grid() -> GridSpec {
    GridSpec::stdgen([8, 8, 12])
}

fn compare(mesh: &FlexiMesh, gv: &[[f32; 3]], gf: &[[u32; 3]]) -> Comparison {
    compare_meshes(&mesh.vertices, &mesh.faces, gv, gf)
}

#[test]
fn grid_vertices_equal_golden_exactly() {
    let g = Golden::open(CASE);
    let golden = g.rows::<3>("grid_verts");
    let spec = grid();
    assert_eq!(golden.len() as u64, spec.n_vertices());
    for (v, q) in golden.iter().enumerate() {
        let p = spec.vertex_position(spec.vertex_coord(v as u64));
        assert_eq!(p.map(f32::to_bits), q.map(f32::to_bits), "vertex {v}");
    }
}

#[test]
fn layer_sdf_equals_golden_bit_exactly() {
    let g = Golden::open(CASE);
    let sdf = g.f32("grid_sdf_raw");
    let sem = g.rows::<4>("grid_semantics");
    for layer in Layer::ALL {
        let l = layer.level();
        let got = layer_sdf(&grid(), &sdf, &sem, layer).unwrap();
        let want = g.f32(&format!("flexi_level{l}_sdf"));
        let n_diff = got
            .sdf
            .iter()
            .zip(&want)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(n_diff, 0, "level {l}: {n_diff} sdf values differ");
        let trig = g.i32(&format!("flexi_level{l}_empty_fix_triggered"))[0] != 0;
        assert_eq!(got.empty_fix_triggered, trig, "level {l}: fix flag");
    }
}

#[test]
fn empty_fix_reproduces_forced_cases() {
    // The raw sdf of the forced cases is not stored; shifting the main case's raw sdf by the same +-100
    // must give a field with no surface, and the fix must restore a centre/boundary pair like the golden one.
    let g = Golden::open(CASE);
    let sdf = g.f32("grid_sdf_raw");
    let sem = g.rows::<4>("grid_semantics");
    for (prefix, shift) in [("fixpos", 100.0f32), ("fixneg", -100.0f32)] {
        let shifted: Vec<f32> = sdf.iter().map(|s| s + shift).collect();
        let got = layer_sdf(&grid(), &shifted, &sem, Layer::Whole).unwrap();
        assert!(got.empty_fix_triggered, "{prefix}");
        let want = g.f32(&format!("{prefix}_level0_sdf"));
        let spec = grid();
        for (v, (a, b)) in got.sdf.iter().zip(&want).enumerate() {
            let i = spec.vertex_coord(v as u64);
            // Only the fixed vertices are pinned down exactly; elsewhere the decoder bias was shifted
            // before the last layer's rounding, so allow float noise.
            if i == spec.center_vertex() || spec.is_boundary_vertex(i) {
                assert!((a - b).abs() <= 1e-3 * b.abs(), "{prefix} v{v}: {a} vs {b}");
            } else {
                assert!(
                    (a - b).abs() <= 1e-3 * b.abs().max(1.0),
                    "{prefix} v{v}: {a} vs {b}"
                );
            }
        }
        assert_eq!(g.i32(&format!("{prefix}_level0_empty_fix_triggered"))[0], 1);
    }
}

fn run_flexi(g: &Golden, sdf: &[f32], gamma: GammaRule) -> FlexiMesh {
    let x = g.rows::<3>("grid_v_deformed");
    let w = g.rows::<21>("grid_weight");
    let lat = DenseLattice::new(grid(), &x, sdf, Some(&w)).unwrap();
    flexicubes::extract_with(&lat, DmcTable::reference(), gamma)
}

#[test]
fn flexicubes_matches_golden_every_level() {
    let g = Golden::open(CASE);
    for l in 0..5 {
        let sdf = g.f32(&format!("flexi_level{l}_sdf"));
        let mesh = run_flexi(&g, &sdf, GammaRule::Half);
        let (gv, gf) = golden_mesh(&g, &format!("flexi_level{l}"));
        assert_matches(&format!("level {l}"), &compare(&mesh, &gv, &gf));
    }
}

#[test]
fn flexicubes_matches_golden_forced_empty_fix() {
    let g = Golden::open(CASE);
    for prefix in ["fixpos", "fixneg"] {
        let sdf = g.f32(&format!("{prefix}_level0_sdf"));
        let mesh = run_flexi(&g, &sdf, GammaRule::Half);
        let (gv, gf) = golden_mesh(&g, &format!("{prefix}_level0"));
        assert_matches(prefix, &compare(&mesh, &gv, &gf));
    }
}

#[test]
fn flexicubes_output_order_matches_golden() {
    let g = Golden::open(CASE);
    for l in 0..5 {
        let sdf = g.f32(&format!("flexi_level{l}_sdf"));
        let mesh = run_flexi(&g, &sdf, GammaRule::Half);
        let (gv, gf) = golden_mesh(&g, &format!("flexi_level{l}"));
        let max_err = mesh
            .vertices
            .iter()
            .zip(&gv)
            .map(|(p, q)| (0..3).map(|a| (p[a] - q[a]).abs()).fold(0f32, f32::max))
            .fold(0f32, f32::max);
        assert!(
            max_err <= VERTEX_TOL,
            "level {l}: vertex order, max err {max_err}"
        );
        assert_eq!(mesh.faces, gf, "level {l}: face order");
    }
}

#[test]
fn inside_joined_rule_does_not_match_golden() {
    // The rejected ambiguity rule must be distinguishable by the golden data, or the match proves nothing.
    let g = Golden::open(CASE);
    let x = g.rows::<3>("grid_v_deformed");
    let w = g.rows::<21>("grid_weight");
    let joined = DmcTable::derive(AmbiguityRule::InsideJoined);
    let mut n_levels_matching = 0;
    for l in 0..5 {
        let sdf = g.f32(&format!("flexi_level{l}_sdf"));
        let (gv, _) = golden_mesh(&g, &format!("flexi_level{l}"));
        let lat = DenseLattice::new(grid(), &x, &sdf, Some(&w)).unwrap();
        let mesh = flexicubes::extract_with(&lat, &joined, GammaRule::Half);
        println!(
            "level {l}: inside-joined gives {} vertices, golden {}",
            mesh.vertices.len(),
            gv.len()
        );
        n_levels_matching += usize::from(mesh.vertices.len() == gv.len());
    }
    assert_eq!(n_levels_matching, 0);
}

#[test]
fn grid_field_replays_samples() {
    let g = Golden::open(CASE);
    let spec = grid();
    let sdf = g.f32("grid_sdf_raw");
    let sem = g.rows::<4>("grid_semantics");
    let dfm = g.rows::<3>("grid_deformation");
    let w = g.rows::<21>("grid_weight");
    let samples: Vec<FieldSample> = (0..sdf.len())
        .map(|v| FieldSample {
            sdf: sdf[v],
            semantics: sem[v],
            rgb: [0.0; 3],
            deformation: dfm[v],
            pad: 0.0,
        })
        .collect();
    assert!(GridField::new(spec, samples[1..].to_vec(), w.clone()).is_err());
    assert!(GridField::new(spec, samples.clone(), w[1..].to_vec()).is_err());
    let field = GridField::new(spec, samples.clone(), w.clone()).unwrap();
    let pts = g.rows::<3>("grid_verts");
    let mut out = vec![FieldSample::default(); pts.len()];
    field.eval_points_cpu(&pts, &mut out);
    assert_eq!(out, samples);
    let cubes = [0u32, 5, 767];
    let mut cw = [[0f32; 21]; 3];
    field.cube_weights_cpu(&spec, &cubes, &mut cw);
    for (k, &c) in cubes.iter().enumerate() {
        assert_eq!(cw[k], w[c as usize]);
    }
}
