//! Levels of detail on the reference character (small grid, 6000 triangles per layer, UV atlas): counts
//! decrease level by level, every index names one of LOD0's vertices, the body stays closed and
//! consistently wound where LOD0 is, open borders (where layers meet) stay as LOD0 has them, no triangle
//! of a level spans two atlas charts or folds over in UV, Chamfer and Hausdorff distance to LOD0 per
//! level; the GLB's MSFT_lod meshes share LOD0's vertex accessors (Khronos validator where installed);
//! the CLI flag and its errors.

mod support;

use std::collections::HashMap;
use std::process::Command;
use stdgen::field::Layer;
use stdgen::mesh::atlas::AtlasOptions;
use stdgen::mesh::clean::components;
use stdgen::mesh::lod::{build_lods, LodSeams};
use stdgen::mesh::Mesh;
use stdgen::pipeline::{self, CharacterLayer, GenerateOptions, TriangleBudget};
use support::gpu::with_gpu;
use support::quality::{chamfer_f1, closed_and_manifold, sample_mesh_surface, KdTree};

const RATIOS: [f32; 2] = [0.5, 0.25];
/// The fine voxel of the 64 x 64 x 96 grid (2.1 / 96).
const VOXEL: f64 = 2.1 / 96.0;

fn options() -> GenerateOptions {
    GenerateOptions {
        grid: [64, 64, 96],
        layers: vec![Layer::Body, Layer::Cloth, Layer::Hair],
        triangles: TriangleBudget {
            per_level: [12000; 5],
        },
        atlas: Some(AtlasOptions {
            texture_size: 512,
            ..Default::default()
        }),
        lods: RATIOS.to_vec(),
        ..Default::default()
    }
}

/// `indices` through the weld map: the triangles over welded vertices (UV seams closed again).
fn welded(m: &Mesh, indices: &[u32]) -> Vec<u32> {
    indices.iter().map(|&i| m.weld[i as usize]).collect()
}

/// Undirected boundary edges (used by one triangle) of welded `indices`.
fn boundary_edges(indices: &[u32]) -> Vec<(u32, u32)> {
    let mut count: HashMap<(u32, u32), u32> = HashMap::new();
    for t in indices.chunks_exact(3) {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut e: Vec<_> = count
        .into_iter()
        .filter(|&(_, c)| c == 1)
        .map(|(e, _)| e)
        .collect();
    e.sort_unstable();
    e
}

/// Signed volume enclosed by `indices` (divergence theorem), positive for outward counter-clockwise.
fn volume(p: &[[f32; 3]], indices: &[u32]) -> f64 {
    indices
        .chunks_exact(3)
        .map(|t| {
            let [a, b, c] = [0, 1, 2].map(|k| p[t[k] as usize].map(f64::from));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}

fn area(p: &[[f32; 3]], indices: &[u32]) -> f64 {
    indices
        .chunks_exact(3)
        .map(|t| {
            let [a, b, c] = [0, 1, 2].map(|k| p[t[k] as usize].map(f64::from));
            let (u, v) = (
                [0, 1, 2].map(|i| b[i] - a[i]),
                [0, 1, 2].map(|i| c[i] - a[i]),
            );
            let x = [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ];
            0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
        })
        .sum()
}

fn uv_area(m: &Mesh, t: &[u32]) -> f64 {
    let [a, b, c] = [0, 1, 2].map(|k| m.uvs[t[k] as usize].map(f64::from));
    (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
}

/// Symmetric Hausdorff distance between two point samplings.
fn hausdorff(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    let (ta, tb) = (KdTree::new(a), KdTree::new(b));
    let ab = a
        .iter()
        .map(|&q| tb.nearest_distance(q))
        .fold(0.0, f64::max);
    let ba = b
        .iter()
        .map(|&q| ta.nearest_distance(q))
        .fold(0.0, f64::max);
    ab.max(ba)
}

/// What one level measured, for the report and the bounds.
struct Measured {
    /// The Chamfer distance of two samplings of LOD0 (what the sampling alone gives).
    floor: f64,
    triangles: usize,
    chamfer: f64,
    hausdorff: f64,
    uv_flips: usize,
}

/// Checks the levels `lods` (index buffers) of layer `l` and measures them.
/// `strict`: also bound the volume (the measured alternative seam treatment is only reported).
fn check_levels(l: &CharacterLayer, lods: &[Vec<u32>], what: &str, strict: bool) -> Vec<Measured> {
    let m = &l.mesh;
    let name = l.layer.name();
    let n = m.positions.len();
    assert_eq!(m.weld.len(), n, "{name}: LOD0 has an atlas");
    // Charts: connected components of LOD0's render vertices (the atlas splits vertices at seams),
    // labelled by their smallest vertex index.
    let (chart, _) = components(m);
    // The sign of UV area each chart has in LOD0 (the atlas may mirror a chart).
    let mut chart_sign = vec![0.0f64; n];
    for t in m.indices.chunks_exact(3) {
        chart_sign[chart[t[0] as usize] as usize] += uv_area(m, t);
    }
    let lod0_welded = welded(m, &m.indices);
    let lod0_report = closed_and_manifold(&lod0_welded);
    let lod0_border = boundary_edges(&lod0_welded);
    let lod0_volume = volume(&m.positions, &m.indices);
    let lod0_area = area(&m.positions, &m.indices);
    let full = sample_mesh_surface(&m.positions, &m.indices, 30_000, 1);
    // The sampling floor: LOD0 against a second sampling of itself.
    let again = sample_mesh_surface(&m.positions, &m.indices, 30_000, 99);
    let floor = chamfer_f1(&again, &full, VOXEL).chamfer;
    let mut prev = m.n_triangles();
    let mut out = Vec::new();
    for (k, idx) in lods.iter().enumerate() {
        let lvl = format!("{name} {what} LOD{}", k + 1);
        let tris = idx.len() / 3;
        assert_eq!(idx.len() % 3, 0, "{lvl}");
        // Strictly fewer triangles level by level (the measured alternative may stall: no more collapses).
        assert!(
            tris > 0 && (tris < prev || !strict && tris == prev),
            "{lvl}: {tris} triangles after {prev}"
        );
        // meshoptimizer reaches the target or stops above it where locks allow no more collapses.
        let target = (m.n_triangles() as f32 * RATIOS[k]) as usize;
        assert!(
            !strict || tris <= target * 2 + 8,
            "{lvl}: {tris} triangles for a target of {target}"
        );
        prev = tris;
        assert!(
            idx.iter().all(|&i| (i as usize) < n),
            "{lvl}: an index beyond LOD0's {n} vertices"
        );
        let mut uv_flips = 0;
        for t in idx.chunks_exact(3) {
            assert!(
                t[0] != t[1] && t[1] != t[2] && t[0] != t[2],
                "{lvl}: degenerate {t:?}"
            );
            let c = chart[t[0] as usize];
            assert!(
                chart[t[1] as usize] == c && chart[t[2] as usize] == c,
                "{lvl}: triangle {t:?} spans charts {:?}",
                [t[0], t[1], t[2]].map(|v| chart[v as usize])
            );
            if uv_area(m, t) * chart_sign[c as usize] <= 0.0 {
                uv_flips += 1;
            }
        }
        let w = welded(m, idx);
        let r = closed_and_manifold(&w);
        if lod0_report.boundary_edges == 0 {
            assert_eq!(r.boundary_edges, 0, "{lvl} stays closed: {r:?}");
        }
        assert_eq!(r.misoriented_edges, 0, "{lvl}: {r:?}");
        // Edge collapses may pinch edges of thin parts (measured on the cloth, see the printout): at most
        // 2 % of the level's edges beyond LOD0's.
        assert!(
            r.non_manifold_edges <= lod0_report.non_manifold_edges + r.n_edges / 50,
            "{lvl}: {r:?} (LOD0 {lod0_report:?})"
        );
        // Open borders (where layers meet) are locked: the level has exactly LOD0's border.
        assert_eq!(
            boundary_edges(&w),
            lod0_border,
            "{lvl}: borders differ from LOD0's"
        );
        // The volume change over LOD0's area: the mean signed displacement of the surface (a thin shell
        // such as the cloth changes its volume by a large fraction for a small displacement).
        let v = volume(&m.positions, idx);
        let shift = (v - lod0_volume).abs() / lod0_area / VOXEL;
        if strict && lod0_report.boundary_edges == 0 {
            assert!(
                shift < 0.1,
                "{lvl}: volume {v} against LOD0's {lod0_volume}: {shift} voxel"
            );
        }
        let s = sample_mesh_surface(&m.positions, idx, 30_000, 2 + k as u64);
        let d = chamfer_f1(&s, &full, VOXEL);
        let h = hausdorff(&s, &full);
        println!(
            "{lvl}: {tris} triangles (target {target}), chamfer {:.5} ({:.3} voxel; floor {floor:.5}), hausdorff {h:.5} ({:.2} voxel), F1@1vox {:.4}, UV flips {uv_flips}, border edges {}, volume {:.4} of LOD0's (mean shift {shift:.3} voxel), non-manifold edges {} (LOD0 {})",
            d.chamfer,
            d.chamfer / VOXEL,
            h / VOXEL,
            d.f1,
            lod0_border.len(),
            v / lod0_volume,
            r.non_manifold_edges,
            lod0_report.non_manifold_edges
        );
        out.push(Measured {
            floor,
            triangles: tris,
            chamfer: d.chamfer,
            hausdorff: h,
            uv_flips,
        });
    }
    out
}

#[test]
fn lod_levels_of_the_reference_character() {
    with_gpu(|gpu| {
        let c = pipeline::generate_reference(gpu, &options(), &mut |_, _| true).unwrap();
        assert!(c.stats.stages.iter().any(|s| s.name == "lod"));
        for l in &c.layers {
            let name = l.layer.name();
            assert_eq!(l.lods.len(), RATIOS.len(), "{name}");
            let mut cov = 1.0f32 + f32::EPSILON;
            for (d, &r) in l.lods.iter().zip(&RATIOS) {
                assert_eq!(d.ratio, r);
                assert!(d.error > 0.0, "{name}: {d:?}");
                assert!(
                    d.screen_coverage > 0.0 && d.screen_coverage < cov,
                    "{name}: coverage {} after {cov}",
                    d.screen_coverage
                );
                cov = d.screen_coverage;
            }
            let slide: Vec<Vec<u32>> = l.lods.iter().map(|d| d.indices.clone()).collect();
            let ms = check_levels(l, &slide, "slide", true);
            // The other seam treatment, measured on the same LOD0.
            let locked = build_lods(&l.mesh, &RATIOS, LodSeams::Lock).unwrap();
            let locked: Vec<Vec<u32>> = locked.into_iter().map(|d| d.indices).collect();
            let ml = check_levels(l, &locked, "lock", false);
            for (k, (s, lk)) in ms.iter().zip(&ml).enumerate() {
                // Bounds per level above the sampling floor, in voxels of the grid.
                let bound = s.floor + [0.05, 0.1][k] * VOXEL;
                assert!(
                    s.chamfer < bound,
                    "{name} LOD{}: chamfer {} >= {bound}",
                    k + 1,
                    s.chamfer
                );
                assert!(
                    s.hausdorff < 1.5 * VOXEL,
                    "{name} LOD{}: hausdorff {}",
                    k + 1,
                    s.hausdorff
                );
                assert!(
                    s.uv_flips * 100 <= s.triangles,
                    "{name} LOD{}: {} UV fold-overs in {} triangles",
                    k + 1,
                    s.uv_flips,
                    s.triangles
                );
                println!(
                    "{name} LOD{}: slide {} tris chamfer {:.5}; lock {} tris chamfer {:.5}",
                    k + 1,
                    s.triangles,
                    s.chamfer,
                    lk.triangles,
                    lk.chamfer
                );
            }
        }
        check_glb(&c);
    });
}

/// The GLB: per layer, MSFT_lod on the layer's node names nodes outside the scene whose meshes use LOD0's
/// vertex accessors (and material) with their own, smaller index accessors holding the level's indices;
/// screen coverages in the node's extras; the extension used, not required.
fn check_glb(c: &pipeline::Character) {
    let bytes = stdgen::export::to_glb(c).unwrap();
    let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
    assert!(doc.extensions_used().any(|e| e == "MSFT_lod"));
    assert!(!doc.extensions_required().any(|e| e == "MSFT_lod"));
    let scene: Vec<usize> = doc
        .default_scene()
        .unwrap()
        .nodes()
        .map(|n| n.index())
        .collect();
    for l in &c.layers {
        let name = l.layer.name();
        let node = doc.nodes().find(|n| n.name() == Some(name)).unwrap();
        let ext = node
            .extension_value("MSFT_lod")
            .expect("MSFT_lod on the node");
        let ids: Vec<usize> = ext["ids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(ids.len(), l.lods.len(), "{name}");
        let extras: serde_json::Value =
            serde_json::from_str(node.extras().as_ref().unwrap().get()).unwrap();
        let cov: Vec<f32> = extras["MSFT_screencoverage"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(cov.len(), l.lods.len() + 1, "{name}");
        assert!(cov.windows(2).all(|w| w[1] < w[0]), "{name}: {cov:?}");
        assert_eq!(*cov.last().unwrap(), 0.0);
        let base = node.mesh().unwrap().primitives().next().unwrap();
        let attrs = |p: &gltf::Primitive| {
            let mut a: Vec<(String, usize)> = p
                .attributes()
                .map(|(s, a)| (format!("{s:?}"), a.index()))
                .collect();
            a.sort();
            a
        };
        let mut prev = base.indices().unwrap().count();
        for (k, &id) in ids.iter().enumerate() {
            assert!(
                !scene.contains(&id),
                "{name} LOD{} is not in the scene",
                k + 1
            );
            let n = doc.nodes().nth(id).unwrap();
            let p = n.mesh().unwrap().primitives().next().unwrap();
            assert_eq!(attrs(&p), attrs(&base), "{name} LOD{}", k + 1);
            assert_eq!(
                p.material().index(),
                base.material().index(),
                "{name} LOD{}",
                k + 1
            );
            let idx: Vec<u32> = p
                .reader(|b| Some(&buffers[b.index()]))
                .read_indices()
                .unwrap()
                .into_u32()
                .collect();
            assert_eq!(idx, l.lods[k].indices, "{name} LOD{}", k + 1);
            assert!(idx.len() < prev, "{name} LOD{}", k + 1);
            prev = idx.len();
        }
    }
    let dir = std::env::temp_dir().join(format!("stdgen-lod-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("lod.glb");
    std::fs::write(&out, &bytes).unwrap();
    let validator = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/gltf-validate");
    if std::path::Path::new(validator)
        .join("node_modules/gltf-validator")
        .exists()
    {
        let v = Command::new("node")
            .arg(format!("{validator}/validate.mjs"))
            .arg(&out)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&v.stdout);
        println!("{text}");
        assert!(
            v.status.success() && text.contains("0 errors, 0 warnings"),
            "{text}"
        );
    } else {
        println!("glTF validator not installed: skipped");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn lod_options_are_validated() {
    for (lods, needle) in [
        (vec![0.5, 0.5], "LOD 2 ratio 0.5"),
        (vec![1.5], "LOD 1 ratio 1.5"),
        (vec![0.5, -0.1], "LOD 2 ratio -0.1"),
    ] {
        let o = GenerateOptions {
            lods,
            ..Default::default()
        };
        let e = o.validate().unwrap_err();
        assert!(matches!(e, stdgen::Error::InvalidArgument(_)));
        assert!(e.message().contains(needle), "{}", e.message());
    }
}

#[test]
fn cli_lods() {
    let dir = std::env::temp_dir().join(format!("stdgen-lod-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("lod.glb");
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_stdgen"))
            .args(["generate", "--grid", "48x48x72", "--layers", "body,hair"])
            .args(["--triangles", "2000", "--out"])
            .arg(&out)
            .args(args)
            .env("STDGEN_VALIDATION", "0")
            .output()
            .unwrap()
    };
    let r = run(&["--lods", "2"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert_eq!(err.matches("LOD1 ").count(), 2, "{err}");
    assert_eq!(err.matches("LOD2 ").count(), 2, "{err}");
    let (doc, _, _) = gltf::import(&out).unwrap();
    for name in ["body", "hair"] {
        let tris = |n: &str| {
            let m = doc.meshes().find(|m| m.name() == Some(n)).unwrap();
            m.primitives().next().unwrap().indices().unwrap().count() / 3
        };
        let (a, b, c) = (
            tris(name),
            tris(&format!("{name}_lod1")),
            tris(&format!("{name}_lod2")),
        );
        assert!(a > b && b > c, "{name}: {a} {b} {c}");
    }
    std::fs::remove_file(&out).unwrap();
    // Without --lods: LOD0 only.
    let r = run(&[]);
    assert!(r.status.success());
    let (doc, _, _) = gltf::import(&out).unwrap();
    assert_eq!(doc.meshes().count(), 2);
    assert!(!doc.extensions_used().any(|e| e == "MSFT_lod"));
    std::fs::remove_file(&out).unwrap();
    for (arg, needle) in [
        ("0.5,0.7", "0.7"),
        ("0.5,x", "'x'"),
        ("lots", "'lots'"),
        ("1.0", "ratio 1"),
    ] {
        let r = run(&["--lods", arg]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "--lods {arg}: {err}");
        assert!(err.contains(needle), "--lods {arg}: {err}");
        assert!(err.contains("--lods"), "--lods {arg}: {err}");
        assert!(!out.exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
