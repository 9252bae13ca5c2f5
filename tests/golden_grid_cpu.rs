//! The CPU grid stage (lattice, layer sdf, FlexiCubes) against the reference run in `golden/slrm_tiny`.

mod support;

use stdgen::extract::cpu::dense_flexicubes::{
    self as flexicubes, DenseLattice, FlexiMesh, GammaRule,
};
use stdgen::extract::cpu::dense_layer_sdf::layer_sdf;
use stdgen::extract::dmc_table::{AmbiguityRule, DmcTable};
use stdgen::field::{Field, FieldSample, GridField};
use stdgen::field::{GridSpec, Layer};
use support::meshcmp::{
    assert_matches_within, compare_meshes, golden_mesh, Comparison, REPLAY_VERTEX_TOL,
};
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
        assert_eq!(got.sdf.len(), want.len(), "level {l}: sdf length");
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

/// Bound of [`empty_fix_reproduces_forced_cases`], in units of the spacing of f32 values at the golden value
/// (`ulp(b) = 2^(exponent(b) - 23)`, 7.6e-6 near 100). The reference added its +-100 to the decoder's bias,
/// before the last layer's rounding; shifting the rounded raw sdf instead moves every value by at most one
/// rounding at |sdf| ~ 100, and the centre/boundary values (`1 - min`, `-1 - max`) by one more.
/// Measured (printed): 1 ulp at the shifted vertices, 0 at the fixed ones; bound 2 ulp, i.e. 1.5e-5 near 100, against 0.1 (a quarter of the
/// raw sdf's spread) that `1e-3 * |b|` allowed.
const FORCED_SDF_ULPS: f32 = 2.0;

/// Spacing of f32 values at `x`.
fn ulp(x: f32) -> f32 {
    let b = x.abs().to_bits() & 0x7f80_0000;
    f32::from_bits(b).max(f32::MIN_POSITIVE) * f32::EPSILON
}

#[test]
fn empty_fix_reproduces_forced_cases() {
    // The raw sdf of the forced cases is not stored; shifting the main case's raw sdf by the same +-100
    // must give a field with no surface, and the fix must restore a centre/boundary pair like the golden one.
    let g = Golden::open(CASE);
    let sdf = g.f32("grid_sdf_raw");
    let sem = g.rows::<4>("grid_semantics");
    let spec = grid();
    for (prefix, shift) in [("fixpos", 100.0f32), ("fixneg", -100.0f32)] {
        let shifted: Vec<f32> = sdf.iter().map(|s| s + shift).collect();
        let got = layer_sdf(&spec, &shifted, &sem, Layer::Whole).unwrap();
        assert!(got.empty_fix_triggered, "{prefix}");
        let want = g.f32(&format!("{prefix}_level0_sdf"));
        assert_eq!(got.sdf.len(), want.len(), "{prefix}: sdf length");
        assert_eq!(
            want.len() as u64,
            spec.n_vertices(),
            "{prefix}: one value per vertex"
        );
        // Worst error in ulps at the golden value, for the fixed (centre + boundary) and the other vertices.
        let (mut fixed, mut other) = (0f32, 0f32);
        for (v, (a, b)) in got.sdf.iter().zip(&want).enumerate() {
            let i = spec.vertex_coord(v as u64);
            let e = (a - b).abs() / ulp(*b);
            let is_fixed = i == spec.center_vertex() || spec.is_boundary_vertex(i);
            if is_fixed {
                fixed = fixed.max(e);
            } else {
                other = other.max(e);
            }
            assert!(
                e <= FORCED_SDF_ULPS,
                "{prefix} v{v} ({}): {a} vs {b}: {e} ulp",
                if is_fixed { "fixed" } else { "shifted" }
            );
        }
        println!("{prefix}: worst |sdf - golden| {fixed} ulp at the fixed vertices, {other} ulp elsewhere (bound {FORCED_SDF_ULPS})");
        assert_eq!(g.i32(&format!("{prefix}_level0_empty_fix_triggered"))[0], 1);
    }
}

/// The vertices the empty-shape fix writes: the golden centre index and boundary shell are exactly what
/// `GridSpec::center_vertex` / `is_boundary_vertex` name, and the fix writes `1 - min` / `-1 - max` there.
#[test]
fn empty_fix_centre_and_boundary_equal_golden_indices() {
    let g = Golden::open(CASE);
    let spec = grid();
    let centre = g.i64("grid_center_indices");
    assert_eq!(centre, [spec.vertex_index(spec.center_vertex()) as i64]);
    let golden: Vec<i64> = g.i64("grid_boundary_indices");
    let mut sorted = golden.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), golden.len(), "golden boundary indices repeat");
    let ours: Vec<i64> = (0..spec.n_vertices())
        .filter(|&v| spec.is_boundary_vertex(spec.vertex_coord(v)))
        .map(|v| v as i64)
        .collect();
    println!(
        "boundary shell: {} vertices (golden {}), centre {centre:?}",
        ours.len(),
        golden.len()
    );
    assert_eq!(ours, sorted, "boundary shell");
    // The golden fix wrote exactly these: in the forced cases' level sdf, the vertices that are not the
    // shifted raw sdf (within the bound of `empty_fix_reproduces_forced_cases`) are the centre and the shell.
    let raw = g.f32("grid_sdf_raw");
    let mut fixed = sorted.clone();
    fixed.push(centre[0]);
    fixed.sort_unstable();
    for (prefix, shift) in [("fixpos", 100.0f32), ("fixneg", -100.0f32)] {
        let s = g.f32(&format!("{prefix}_level0_sdf"));
        let modified: Vec<i64> = (0..s.len())
            .filter(|&v| (s[v] - (raw[v] + shift)).abs() > FORCED_SDF_ULPS * ulp(s[v]))
            .map(|v| v as i64)
            .collect();
        assert_eq!(modified, fixed, "{prefix}: vertices the fix modified");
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
        assert_matches_within(
            &format!("level {l}"),
            &compare(&mesh, &gv, &gf),
            REPLAY_VERTEX_TOL,
        );
    }
}

#[test]
fn flexicubes_matches_golden_forced_empty_fix() {
    let g = Golden::open(CASE);
    for prefix in ["fixpos", "fixneg"] {
        let sdf = g.f32(&format!("{prefix}_level0_sdf"));
        let mesh = run_flexi(&g, &sdf, GammaRule::Half);
        let (gv, gf) = golden_mesh(&g, &format!("{prefix}_level0"));
        assert_matches_within(prefix, &compare(&mesh, &gv, &gf), REPLAY_VERTEX_TOL);
    }
}

#[test]
fn flexicubes_output_order_matches_golden() {
    let g = Golden::open(CASE);
    for l in 0..5 {
        let sdf = g.f32(&format!("flexi_level{l}_sdf"));
        let mesh = run_flexi(&g, &sdf, GammaRule::Half);
        let (gv, gf) = golden_mesh(&g, &format!("flexi_level{l}"));
        assert_eq!(mesh.vertices.len(), gv.len(), "level {l}: vertex count");
        let max_err = mesh
            .vertices
            .iter()
            .zip(&gv)
            .map(|(p, q)| (0..3).map(|a| (p[a] - q[a]).abs()).fold(0f32, f32::max))
            .fold(0f32, f32::max);
        assert!(
            max_err <= REPLAY_VERTEX_TOL,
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
    let invalid = |e: stdgen::Error, needle: &str| {
        assert!(matches!(e, stdgen::Error::InvalidArgument(_)), "{e:?}");
        assert!(e.message().contains(needle), "'{needle}' not named: {e}");
    };
    invalid(
        GridField::new(spec, samples[1..].to_vec(), w.clone()).unwrap_err(),
        "has 1053 vertices but got 1052 samples",
    );
    invalid(
        GridField::new(spec, samples.clone(), w[1..].to_vec()).unwrap_err(),
        "has 768 cubes but got 767 weight rows",
    );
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
