//! The built-in reference character end to end on the GPU (lavapipe, validation on): its kernel against
//! the CPU reference, coarse-to-fine against dense, accuracy against the analytic truth at the StdGEN++
//! grid, closedness of the body, hollowness of the cloth, determinism.

mod support;

use stdgen::field::reference::ReferenceCharacter;
use stdgen::field::Layer;
use stdgen::field::{Field, FieldSample};
use stdgen::mesh::model_to_output;
use stdgen::pipeline::{generate_reference, GenerateOptions};
use support::gpu::{with_gpu, Rng};
use support::quality::{chamfer_f1, closed_and_manifold, sample_mesh_surface, winding_numbers};

/// The field kernel against its CPU reference on odd point counts: sdf within 2e-6 absolute (the WGSL and
/// Rust run the same f32 operations; GPU sqrt/exp may differ by an ulp or two), probabilities and colours
/// within 1e-5.
#[test]
fn reference_character_kernel_matches_cpu_reference() {
    with_gpu(|gpu| {
        let field = ReferenceCharacter::default();
        let dev = field.device(gpu).unwrap();
        let mut rng = Rng(11);
        for &n in &[1usize, 13, 63, 64, 65, 4099, 100_003] {
            let pts: Vec<[f32; 3]> = (0..n)
                .map(|_| {
                    [
                        rng.uniform(-0.75, 0.75),
                        rng.uniform(-0.75, 0.75),
                        rng.uniform(-1.1, 1.1),
                    ]
                })
                .collect();
            let p4: Vec<[f32; 4]> = pts.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
            let points = gpu.buffer_from("points", &p4).unwrap();
            let out = gpu.buffer("samples", (n as u64 + 1) * 48).unwrap();
            let guard = FieldSample {
                sdf: 7.0,
                ..Default::default()
            };
            out.write(0, &vec![guard; n + 1]).unwrap();
            let mut rec = gpu.record("reference character test");
            dev.record_points(&mut rec, points.all(), out.all(), n as u32)
                .unwrap();
            rec.submit().unwrap();
            let got: Vec<FieldSample> = out.read(0, n + 1).unwrap();
            let mut want = vec![FieldSample::default(); n];
            field.eval_points_cpu(&pts, &mut want);
            assert_eq!(got.len(), n + 1);
            let (mut e_sdf, mut e_sem, mut e_rgb) = (0f32, 0f32, 0f32);
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    g.sdf.is_finite() && g.semantics.iter().chain(&g.rgb).all(|v| v.is_finite()),
                    "n={n}: non-finite"
                );
                e_sdf = e_sdf.max((g.sdf - w.sdf).abs());
                for c in 0..4 {
                    e_sem = e_sem.max((g.semantics[c] - w.semantics[c]).abs());
                }
                for c in 0..3 {
                    e_rgb = e_rgb.max((g.rgb[c] - w.rgb[c]).abs());
                }
            }
            println!("n={n}: max |sdf| err {e_sdf:.2e}, semantics {e_sem:.2e}, rgb {e_rgb:.2e}");
            assert!(e_sdf <= 2e-6, "n={n}: sdf error {e_sdf}");
            assert!(e_sem <= 1e-5, "n={n}: semantics error {e_sem}");
            assert!(e_rgb <= 1e-5, "n={n}: rgb error {e_rgb}");
            assert_eq!(got[n], guard, "n={n}: wrote past the output");
        }
    });
}

/// Bit pattern of a position, for exact matching.
fn key(p: &[f32; 3]) -> [u32; 3] {
    p.map(f32::to_bits)
}

#[test]
fn coarse_to_fine_equals_dense_at_128x128x192() {
    with_gpu(|gpu| {
        let mut opts = GenerateOptions {
            grid: [128, 128, 192],
            layers: Layer::ALL.to_vec(),
            ..Default::default()
        };
        let sparse = generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        opts.coarse_to_fine = false;
        let dense = generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        assert!(
            sparse.stats.field_evals < dense.stats.field_evals / 2,
            "coarse-to-fine must evaluate far less"
        );
        assert_eq!(
            sparse.layers.len(),
            Layer::ALL.len(),
            "coarse-to-fine layers"
        );
        assert_eq!(dense.layers.len(), Layer::ALL.len(), "dense layers");
        for (s, d) in sparse.layers.iter().zip(&dense.layers) {
            assert_eq!(s.layer, d.layer, "layer order");
            assert!(!d.mesh.indices.is_empty(), "{}: empty mesh", d.layer.name());
            let (sm, dm) = (&s.mesh, &d.mesh);
            println!(
                "{}: {} / {} vertices, {} / {} triangles",
                s.layer.name(),
                sm.positions.len(),
                dm.positions.len(),
                sm.n_triangles(),
                dm.n_triangles()
            );
            assert_eq!(
                sm.positions.len(),
                dm.positions.len(),
                "{}: vertex count",
                s.layer.name()
            );
            assert_eq!(
                sm.indices.len(),
                dm.indices.len(),
                "{}: index count",
                s.layer.name()
            );
            // Same vertices bit for bit (possibly in another order) and the same triangles through that map.
            let mut at = std::collections::HashMap::new();
            for (i, p) in dm.positions.iter().enumerate() {
                assert!(
                    at.insert(key(p), i as u32).is_none(),
                    "duplicate dense vertex"
                );
            }
            let map: Vec<u32> = sm
                .positions
                .iter()
                .map(|p| *at.get(&key(p)).expect("vertex missing from dense"))
                .collect();
            let canon = |t: [u32; 3]| {
                let r = (0..3).min_by_key(|&k| t[k]).unwrap();
                [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
            };
            let mut a: Vec<[u32; 3]> = sm
                .indices
                .chunks_exact(3)
                .map(|t| canon([map[t[0] as usize], map[t[1] as usize], map[t[2] as usize]]))
                .collect();
            let mut b: Vec<[u32; 3]> = dm
                .indices
                .chunks_exact(3)
                .map(|t| canon([t[0], t[1], t[2]]))
                .collect();
            a.sort_unstable();
            b.sort_unstable();
            assert!(a == b, "{}: triangles differ", s.layer.name());
        }
    });
}

#[test]
fn layers_match_the_analytic_truth_at_256x256x384() {
    with_gpu(|gpu| {
        let opts = GenerateOptions {
            layers: vec![Layer::Body, Layer::Cloth, Layer::Hair, Layer::Whole],
            ..Default::default()
        };
        let c = generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        let got: Vec<Layer> = c.layers.iter().map(|l| l.layer).collect();
        assert_eq!(got, opts.layers, "the requested layers, in order");
        let truth = ReferenceCharacter::default();
        let whole = c.layer(Layer::Whole).unwrap();
        let (lo, hi) = whole.bounds;
        let diag = ((0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f32>()).sqrt() as f64;
        let threshold = 0.005 * diag;
        println!("bounding-box diagonal {diag:.4}, F1 threshold {threshold:.5}");
        for l in &c.layers {
            let gt: Vec<[f32; 3]> = truth
                .sample_surface(l.layer, 100_000, 5)
                .into_iter()
                .map(model_to_output)
                .collect();
            let pred = sample_mesh_surface(&l.mesh.positions, &l.mesh.indices, 100_000, 6);
            let m = chamfer_f1(&pred, &gt, threshold);
            println!(
                "{:<6} chamfer {:.6} (pred->gt {:.6}, gt->pred {:.6}) P {:.4} R {:.4} F1 {:.4}",
                l.layer.name(),
                m.chamfer,
                m.pred_to_gt,
                m.gt_to_pred,
                m.precision,
                m.recall,
                m.f1
            );
            assert!(m.f1 >= 0.99, "{}: F1 {} < 0.99", l.layer.name(), m.f1);
            // With 1e5 samples per set the mean nearest-neighbour spacing alone is ~0.002: the bound is
            // that sampling floor plus a margin, far below the F1 threshold.
            assert!(
                m.chamfer <= 0.3 * threshold,
                "{}: chamfer {}",
                l.layer.name(),
                m.chamfer
            );
        }

        let body = c.layer(Layer::Body).unwrap();
        let rep = closed_and_manifold(&body.mesh.indices);
        println!("body: {rep:?}");
        assert!(
            rep.is_closed_manifold(),
            "body mesh must be closed and manifold: {rep:?}"
        );

        // Hollow cloth: points inside the body deeper than two fine voxels are outside the cloth solid.
        let voxel = 2.1f32 / 384.0;
        let mut rng = Rng(3);
        let mut deep = Vec::new();
        while deep.len() < 300 {
            let p = [
                rng.uniform(-0.4, 0.4),
                rng.uniform(-0.7, 0.7),
                rng.uniform(-1.0, 0.95),
            ];
            if truth.parts(p).body < -2.0 * voxel {
                deep.push(p);
            }
        }
        let cloth = c.layer(Layer::Cloth).unwrap();
        let q: Vec<[f32; 3]> = deep.iter().map(|&p| model_to_output(p)).collect();
        let w = winding_numbers(&cloth.mesh.positions, &cloth.mesh.indices, &q);
        let inside = w.iter().filter(|&&x| x > 0.5).count();
        println!(
            "deep body points inside the cloth mesh: {inside} / {}",
            w.len()
        );
        assert_eq!(
            inside, 0,
            "the cloth must be a shell around the body, not a solid containing it"
        );
        // And the cloth is really there: points inside the shell material are inside the cloth mesh.
        let mut shell = Vec::new();
        while shell.len() < 100 {
            let p = [
                rng.uniform(-0.4, 0.4),
                rng.uniform(-0.7, 0.7),
                rng.uniform(-1.0, 0.95),
            ];
            let d = truth.parts(p);
            if d.cloth < -0.003 && d.body > 0.003 {
                shell.push(model_to_output(p));
            }
        }
        let w = winding_numbers(&cloth.mesh.positions, &cloth.mesh.indices, &shell);
        let hits = w.iter().filter(|&&x| x > 0.5).count();
        assert!(
            hits >= 95,
            "only {hits}/100 points of the cloth material are inside the cloth mesh"
        );
    });
}

#[test]
fn generation_is_deterministic() {
    with_gpu(|gpu| {
        let opts = GenerateOptions {
            grid: [64, 64, 96],
            ..Default::default()
        };
        let a = generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        let b = generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        assert_eq!(a.layers.len(), Layer::DEFAULT.len(), "the default layers");
        assert_eq!(
            b.layers.len(),
            a.layers.len(),
            "layer count of the second run"
        );
        for (x, y) in a.layers.iter().zip(&b.layers) {
            assert_eq!(x.layer, y.layer);
            assert!(!x.mesh.indices.is_empty(), "{}: empty mesh", x.layer.name());
            let bits = |m: &stdgen::mesh::Mesh| {
                let mut v: Vec<u32> = m.positions.iter().flatten().map(|f| f.to_bits()).collect();
                v.extend(m.normals.iter().flatten().map(|f| f.to_bits()));
                v.extend(m.colors.iter().flatten().map(|f| f.to_bits()));
                v.extend(&m.indices);
                v
            };
            assert!(
                bits(&x.mesh) == bits(&y.mesh),
                "{}: two runs differ",
                x.layer.name()
            );
        }
        assert_eq!(
            stdgen::export::to_glb(&a).unwrap(),
            stdgen::export::to_glb(&b).unwrap(),
            "GLB bytes differ between runs"
        );
    });
}
