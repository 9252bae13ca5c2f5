//! Clean-up and simplification of the reference character's layers at the default grid: the clean-up
//! removes the sub-voxel bubbles and enclosed cavities whole, so every layer stays closed and manifold and
//! the cloth stays one hollow shell; the simplified layers meet their budgets, stay closed, and stay on
//! the full surface (Chamfer distance near the sampling floor).

mod support;

use std::process::Command;
use stdgen::field::Layer;
use stdgen::mesh::clean::components;
use stdgen::pipeline::{self, GenerateOptions, TriangleBudget};
use support::gpu::with_gpu;
use support::quality::{chamfer_f1, closed_and_manifold, sample_mesh_surface};

/// A fine voxel of the default grid (2.1 / 384).
const VOXEL: f64 = 2.1 / 384.0;

#[test]
fn clean_up_keeps_layers_closed_and_the_cloth_one_shell() {
    with_gpu(|gpu| {
        let raw = GenerateOptions {
            min_island_voxels: 0.0,
            ..Default::default()
        };
        let raw = pipeline::generate_reference(gpu, &raw, &mut |_, _| true).unwrap();
        let c = pipeline::generate_reference(gpu, &GenerateOptions::default(), &mut |_, _| true)
            .unwrap();
        assert_eq!(c.layers.len(), 3);
        assert_eq!(raw.layers.len(), 3);
        for (r, l) in raw.layers.iter().zip(&c.layers) {
            let name = l.layer.name();
            let (_, n_raw) = components(&r.mesh);
            let (_, n) = components(&l.mesh);
            println!("{name}: {n_raw} components -> {n} ({:?})", l.clean);
            assert_eq!(l.clean.components_before, n_raw, "{name}");
            assert_eq!(l.clean.components_after, n, "{name}");
            assert_eq!(
                l.mesh.n_triangles() + l.clean.triangles_removed,
                r.mesh.n_triangles(),
                "{name}: only whole components go"
            );
            let m = closed_and_manifold(&l.mesh.indices);
            assert_eq!(
                (m.boundary_edges, m.non_manifold_edges, m.misoriented_edges),
                (0, 0, 0),
                "{name}: {m:?}"
            );
            // Indices in range, and every kept component at least 2 voxels across (bounding-box diagonal).
            assert!(l
                .mesh
                .indices
                .iter()
                .all(|&v| (v as usize) < l.mesh.positions.len()));
            let (label, _) = components(&l.mesh);
            let mut bb = std::collections::BTreeMap::<u32, ([f32; 3], [f32; 3])>::new();
            for &v in &l.mesh.indices {
                let p = l.mesh.positions[v as usize];
                let e = bb
                    .entry(label[v as usize])
                    .or_insert(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]));
                for ((lo, hi), x) in e.0.iter_mut().zip(e.1.iter_mut()).zip(p) {
                    *lo = lo.min(x);
                    *hi = hi.max(x);
                }
            }
            for (lo, hi) in bb.values() {
                let d: f64 = (0..3)
                    .map(|a| f64::from(hi[a] - lo[a]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(
                    d >= 2.0 * VOXEL * 0.999,
                    "{name}: a kept component {d} across"
                );
            }
        }
        let (body, cloth, hair) = (&c.layers[0], &c.layers[1], &c.layers[2]);
        assert_eq!(
            (body.layer, cloth.layer, hair.layer),
            (Layer::Body, Layer::Cloth, Layer::Hair)
        );
        assert_eq!(body.clean.components_after, 1);
        assert_eq!(hair.clean.components_after, 1, "the 16 specks of hair go");
        // The cloth's bubbles (690 of its 843 components are under one voxel) go; its main shell is
        // most of what stays.
        assert!(cloth.clean.components_before > 800, "{:?}", cloth.clean);
        assert!(cloth.clean.components_after < 100, "{:?}", cloth.clean);
        let (label, _) = components(&cloth.mesh);
        let mut tris = std::collections::BTreeMap::<u32, usize>::new();
        for t in cloth.mesh.indices.chunks_exact(3) {
            *tris.entry(label[t[0] as usize]).or_default() += 1;
        }
        let largest = tris.values().max().copied().unwrap_or(0);
        assert!(
            largest * 100 > cloth.mesh.n_triangles() * 95,
            "one shell holds 95 % of the cloth"
        );
    });
}

#[test]
fn simplified_layers_meet_the_budget_and_stay_on_the_surface() {
    with_gpu(|gpu| {
        let full = pipeline::generate_reference(gpu, &GenerateOptions::default(), &mut |_, _| true)
            .unwrap();
        let opts = GenerateOptions {
            triangles: TriangleBudget::game(),
            ..Default::default()
        };
        let game = pipeline::generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        assert_eq!(game.layers.len(), full.layers.len());
        assert!(game.stats.stages.iter().any(|s| s.name == "simplify"));
        for (f, g) in full.layers.iter().zip(&game.layers) {
            let name = g.layer.name();
            let budget = TriangleBudget::game().of(g.layer);
            let n = g.mesh.n_triangles();
            assert_eq!(
                g.simplified.triangles_before,
                f.mesh.n_triangles(),
                "{name}"
            );
            assert_eq!(g.simplified.triangles_after, n, "{name}");
            assert!(
                n <= budget && n * 10 >= budget * 9,
                "{name}: {n} triangles for {budget}"
            );
            // meshoptimizer's own error estimate: a small fraction of a voxel.
            assert!(
                f64::from(g.simplified.error) < 0.25 * VOXEL,
                "{name}: {:?}",
                g.simplified
            );
            let m = closed_and_manifold(&g.mesh.indices);
            assert_eq!(m.boundary_edges, 0, "{name} stays closed: {m:?}");
            // Edge collapses may pinch a few edges (measured: body 1, cloth 4, hair 0 of ~60k).
            assert!(m.non_manifold_edges <= 16, "{name}: {m:?}");
            let a = sample_mesh_surface(&f.mesh.positions, &f.mesh.indices, 100_000, 1);
            let b = sample_mesh_surface(&g.mesh.positions, &g.mesh.indices, 100_000, 2);
            let d = chamfer_f1(&b, &a, VOXEL);
            println!(
                "{name}: {n} triangles, error {:.2e}, {d:?}",
                g.simplified.error
            );
            // Two samplings of one surface are ~0.0018 apart (the floor at 1e5 samples); measured
            // 0.0012-0.0022 for the three layers.
            assert!(d.chamfer < 0.003, "{name}: {d:?}");
            assert!(d.f1 > 0.98, "{name}: {d:?}");
        }
    });
}

#[test]
fn cli_triangle_budgets() {
    let dir = std::env::temp_dir().join(format!("stdgen-tri-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("game.glb");
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_stdgen"))
            .args(["generate", "--grid", "64x64x96", "--out"])
            .arg(&out)
            .args(args)
            .env("STDGEN_VALIDATION", "0")
            .output()
            .unwrap()
    };
    // Vertex colours: this is about the budgets, not the bake.
    let r = run(&["--triangles", "body=2000,hair=500", "--no-textures"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (doc, _, _) = gltf::import(&out).unwrap();
    let tris = |name: &str| {
        let m = doc.meshes().find(|m| m.name() == Some(name)).unwrap();
        m.primitives().next().unwrap().indices().unwrap().count() / 3
    };
    assert!(
        tris("body") <= 2000 && tris("body") > 1500,
        "{}",
        tris("body")
    );
    assert!(tris("hair") <= 500, "{}", tris("hair"));
    assert!(
        tris("cloth") > 2000,
        "cloth keeps the CLI's default (game) budget, above its 64x64x96 mesh: {}",
        tris("cloth")
    );
    std::fs::remove_file(&out).unwrap();
    for (arg, needle) in [
        ("3", "too small"),
        ("body=x", "'x'"),
        ("face=10", "unknown layer 'face'"),
    ] {
        let r = run(&["--triangles", arg]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "--triangles {arg}: {err}");
        assert!(err.contains(needle), "--triangles {arg}: {err}");
        assert!(!out.exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
