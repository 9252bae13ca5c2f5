//! The GPU grid stage (layer SDF + FlexiCubes kernels through the extraction driver) replaying the
//! reference run's grid in `golden/slrm_tiny`, on lavapipe with validation on.

mod support;

use stdgen::extract::{extract, ExtractOptions};
use stdgen::field::{FieldSample, GridField};
use stdgen::field::{GridSpec, Layer};
use support::gpu::with_gpu;
use support::meshcmp::{assert_matches_within, compare_meshes, golden_mesh, REPLAY_VERTEX_TOL};
use support::Golden;

const CASE: &str = "slrm_tiny/case.safetensors";

fn grid() -> GridSpec {
    GridSpec::stdgen([8, 8, 12])
}

/// A replay field of the golden grid stage; `sdf` overrides the raw sdf (the forced empty-fix cases only
/// give the level sdf, which for level 0 is the raw sdf after the fix: replaying it before the fix needs
/// the reference's pre-fix values, which are not stored, so those cases replay the fixed sdf directly).
fn golden_field(g: &Golden, sdf: &[f32]) -> GridField {
    let sem = g.rows::<4>("grid_semantics");
    let def = g.rows::<3>("grid_deformation");
    let samples: Vec<FieldSample> = (0..sdf.len())
        .map(|i| FieldSample {
            sdf: sdf[i],
            semantics: sem[i],
            rgb: [0.5; 3],
            deformation: def[i],
            pad: 0.0,
        })
        .collect();
    GridField::new(grid(), samples, g.rows::<21>("grid_weight")).unwrap()
}

fn dense(layers: Vec<Layer>) -> ExtractOptions {
    let mut o = ExtractOptions::new(grid());
    o.layers = layers;
    o.coarse_to_fine = false;
    o.reference_empty_fix = true;
    o
}

fn faces(indices: &[u32]) -> Vec<[u32; 3]> {
    indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}

#[test]
fn gpu_flexicubes_matches_golden_every_level() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        let field = golden_field(&g, &g.f32("grid_sdf_raw"));
        let ex = extract(gpu, &field, &dense(Layer::ALL.to_vec()), &mut |_, _| true).unwrap();
        assert_eq!(ex.layers.len(), Layer::ALL.len(), "one mesh per level");
        for (l, out) in ex.layers.iter().enumerate() {
            assert_eq!(out.layer.level() as usize, l, "levels in order");
            let (gv, gf) = golden_mesh(&g, &format!("flexi_level{l}"));
            let c = compare_meshes(&out.mesh.positions, &faces(&out.mesh.indices), &gv, &gf);
            assert_matches_within(&format!("gpu level {l}"), &c, REPLAY_VERTEX_TOL);
            let trig = g.i32(&format!("flexi_level{l}_empty_fix_triggered"))[0] != 0;
            assert_eq!(out.empty, trig, "level {l}: empty flag");
        }
    });
}

#[test]
fn gpu_flexicubes_matches_golden_forced_empty_fix() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        for prefix in ["fixpos", "fixneg"] {
            // Shift the raw sdf as the reference's net_sdf bias did, so the GPU empty-shape fix triggers.
            let shift = if prefix == "fixpos" { 100.0 } else { -100.0 };
            let raw: Vec<f32> = g.f32("grid_sdf_raw").iter().map(|s| s + shift).collect();
            let field = golden_field(&g, &raw);
            let ex = extract(gpu, &field, &dense(vec![Layer::Whole]), &mut |_, _| true).unwrap();
            assert_eq!(ex.layers.len(), 1);
            let out = &ex.layers[0];
            assert!(out.empty, "{prefix}: the empty-shape fix must trigger");
            let (gv, gf) = golden_mesh(&g, &format!("{prefix}_level0"));
            let c = compare_meshes(&out.mesh.positions, &faces(&out.mesh.indices), &gv, &gf);
            assert_matches_within(prefix, &c, REPLAY_VERTEX_TOL);
        }
    });
}
