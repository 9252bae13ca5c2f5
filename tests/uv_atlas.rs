//! The UV atlas of the reference character's layers at the default grid and the game budgets: UVs finite
//! and in [0, 1]; no two triangles overlap on a raster of the texture (texel centres, top-left rule); a
//! gutter between charts; every render vertex is its welded vertex with a UV, and the triangles are the
//! input's; TEXCOORD_0 in the GLB; the CLI flag.

mod support;

use std::process::Command;
use stdgen::field::Layer;
use stdgen::mesh::atlas::{self, AtlasOptions};
use stdgen::mesh::clean::components;
use stdgen::mesh::Mesh;
use stdgen::pipeline::{self, GenerateOptions, TriangleBudget};
use support::gpu::with_gpu;

/// The test's texture edge (the size BENCHMARKS.md measured the libraries at).
const SIZE: u32 = 1024;

/// Fixed-point subtexel bits of the rasteriser: shared vertices snap to the same point, so the top-left
/// rule is exact along shared edges.
const SUB: i64 = 8;

/// For every texel (row-major, `size` x `size`) the number of triangles whose interior covers its centre,
/// with the top-left fill rule (an edge exactly through a centre counts for one of the two triangles that
/// share it), and the chart label (`label[vertex]`) of the last such triangle (`u32::MAX`: none).
fn rasterise(mesh: &Mesh, label: &[u32], size: u32) -> (Vec<u8>, Vec<u32>) {
    let n = size as usize;
    let mut count = vec![0u8; n * n];
    let mut owner = vec![u32::MAX; n * n];
    let fix = |uv: [f32; 2]| {
        [0, 1].map(|a| (f64::from(uv[a]) * f64::from(size) * (1 << SUB) as f64).round() as i64)
    };
    for t in mesh.indices.chunks_exact(3) {
        let mut p = [0, 1, 2].map(|k| fix(mesh.uvs[t[k] as usize]));
        let area =
            (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
        if area == 0 {
            continue;
        }
        if area < 0 {
            p.swap(1, 2);
        }
        // The top-left rule as a tie-break: a centre exactly on an edge belongs to the triangle for which
        // the edge points up (or right when horizontal). Two triangles sharing an edge traverse it in
        // opposite directions, so exactly one of them takes the centre.
        let edges = [(p[0], p[1]), (p[1], p[2]), (p[2], p[0])];
        let bias: Vec<i64> = edges
            .iter()
            .map(|(a, b)| {
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let top_left = (dy == 0 && dx > 0) || dy < 0;
                if top_left {
                    0
                } else {
                    -1
                }
            })
            .collect();
        let lo = [0, 1].map(|a| (p.iter().map(|q| q[a]).min().unwrap() >> SUB).max(0));
        let hi =
            [0, 1].map(|a| ((p.iter().map(|q| q[a]).max().unwrap() >> SUB) + 1).min(n as i64 - 1));
        for y in lo[1]..=hi[1] {
            for x in lo[0]..=hi[0] {
                let c = [(x << SUB) + (1 << (SUB - 1)), (y << SUB) + (1 << (SUB - 1))];
                let inside = edges.iter().zip(&bias).all(|((a, b), &bi)| {
                    let e = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
                    e + bi >= 0
                });
                if inside {
                    let i = y as usize * n + x as usize;
                    count[i] = count[i].saturating_add(1);
                    owner[i] = label[t[0] as usize];
                }
            }
        }
    }
    (count, owner)
}

/// The smallest Chebyshev distance (in texels) between two covered texels of different charts, searched
/// up to `reach` (returns `reach + 1` when none is that close).
fn min_chart_distance(owner: &[u32], size: u32, reach: i64) -> i64 {
    let n = size as i64;
    let mut best = reach + 1;
    for y in 0..n {
        for x in 0..n {
            let o = owner[(y * n + x) as usize];
            if o == u32::MAX {
                continue;
            }
            // Only texels on a chart's boundary can be nearest to another chart.
            let edge = [(-1, 0), (1, 0), (0, -1), (0, 1)].iter().any(|(dx, dy)| {
                let (u, v) = (x + dx, y + dy);
                !(0..n).contains(&u) || !(0..n).contains(&v) || owner[(v * n + u) as usize] != o
            });
            if !edge {
                continue;
            }
            for v in (y - reach).max(0)..=(y + reach).min(n - 1) {
                for u in (x - reach).max(0)..=(x + reach).min(n - 1) {
                    let q = owner[(v * n + u) as usize];
                    if q != u32::MAX && q != o {
                        best = best.min((u - x).abs().max((v - y).abs()));
                    }
                }
            }
        }
    }
    best
}

#[test]
fn atlas_of_the_reference_character() {
    with_gpu(|gpu| {
        let base = GenerateOptions {
            triangles: TriangleBudget::game(),
            ..Default::default()
        };
        let plain = pipeline::generate_reference(gpu, &base, &mut |_, _| true).unwrap();
        let a_opts = AtlasOptions {
            texture_size: SIZE,
            ..Default::default()
        };
        let opts = GenerateOptions {
            atlas: Some(a_opts),
            ..base.clone()
        };
        let c = pipeline::generate_reference(gpu, &opts, &mut |_, _| true).unwrap();
        assert!(c.stats.stages.iter().any(|s| s.name == "atlas"));
        assert!(!plain.stats.stages.iter().any(|s| s.name == "atlas"));
        let pad = i64::from(a_opts.padding_texels);
        for (p, l) in plain.layers.iter().zip(&c.layers) {
            let name = l.layer.name();
            let (input, m) = (&p.mesh, &l.mesh);
            let st = l.atlas.expect("atlas stats");
            println!("{name}: {st:?}");
            assert!(p.atlas.is_none() && input.uvs.is_empty() && input.weld.is_empty());

            // The pipeline's atlas is the atlas of the mesh it had (same triangles, deterministic); the
            // body's has the face chart (tests/face_chart.rs).
            let direct = if l.face_chart.is_some() {
                let (d, _, chart) =
                    atlas::unwrap_with_face_chart(input, &p.classes, 1, &a_opts).unwrap();
                assert!(
                    chart == l.face_chart,
                    "{name}: pipeline and direct face chart differ"
                );
                d
            } else {
                atlas::unwrap(input, &a_opts).unwrap().0
            };
            assert_eq!(l.face_chart.is_some(), l.layer == Layer::Body, "{name}");
            assert!(direct == *m, "{name}: pipeline and direct unwrap differ");

            // Render vertices are their welded vertices; triangles are the input's, in order.
            assert_eq!(m.uvs.len(), m.positions.len(), "{name}");
            assert_eq!(m.weld.len(), m.positions.len(), "{name}");
            assert_eq!(m.indices.len(), input.indices.len(), "{name}");
            assert_eq!(st.vertices_before, input.positions.len());
            assert_eq!(st.vertices_after, m.positions.len());
            assert!(m.positions.len() >= input.positions.len());
            for (i, &w) in m.weld.iter().enumerate() {
                let w = w as usize;
                assert!(w < input.positions.len(), "{name}: weld {w}");
                assert_eq!(m.positions[i], input.positions[w], "{name} vertex {i}");
                assert_eq!(m.normals[i], input.normals[w], "{name} vertex {i}");
                assert_eq!(m.colors[i], input.colors[w], "{name} vertex {i}");
            }
            for (k, (&v, &u)) in m.indices.iter().zip(&input.indices).enumerate() {
                assert_eq!(m.weld[v as usize], u, "{name}: corner {k}");
            }

            // UVs finite, in [0, 1], and at least the padding away from the edges.
            let edge = a_opts.padding_texels as f32 / SIZE as f32;
            for uv in &m.uvs {
                assert!(uv.iter().all(|x| x.is_finite()), "{name}: {uv:?}");
                assert!(
                    uv.iter()
                        .all(|&x| x >= edge * 0.999 && x <= 1.0 - edge * 0.999),
                    "{name}: {uv:?} within {} texels of the edge",
                    a_opts.padding_texels
                );
            }

            // No two triangles overlap: coverage count <= 1 on every texel.
            let (label, n_charts) = components(m);
            let (count, owner) = rasterise(m, &label, SIZE);
            let over = count.iter().filter(|&&c| c > 1).count();
            let covered = count.iter().filter(|&&c| c > 0).count();
            println!(
                "{name}: {n_charts} connected UV islands, {covered} texels covered ({:.3}), {over} overlapped",
                covered as f64 / f64::from(SIZE * SIZE)
            );
            assert_eq!(over, 0, "{name}: {over} texels covered twice");
            assert!(n_charts <= st.charts, "{name}: charts share no vertex");
            // Utilisation as reported matches the raster within a few percent (the raster counts centres).
            let raster_util = covered as f32 / (SIZE * SIZE) as f32;
            assert!(
                (raster_util - st.utilisation).abs() < 0.05,
                "{name}: raster {raster_util} vs {}",
                st.utilisation
            );

            // Gutter: texels of different charts are at least 2 x padding apart (Chebyshev), i.e. at least
            // 2 x padding - 1 empty texels between any two charts (7 for the default 4), uvunwrap's promise
            // for padding. Measured: 9 on all three layers (8 empty texels).
            let d = min_chart_distance(&owner, SIZE, 4 * pad);
            println!(
                "{name}: nearest texels of two charts {d} texels apart (searched up to {})",
                4 * pad
            );
            assert!(
                d >= 2 * pad,
                "{name}: charts {d} texels apart, padding {pad}"
            );
        }

        // TEXCOORD_0 in the GLB, equal to the mesh's UVs.
        let glb = stdgen::export::to_glb(&c).unwrap();
        let (doc, buffers, _) = gltf::import_slice(&glb).unwrap();
        for l in &c.layers {
            let mesh = doc
                .meshes()
                .find(|m| m.name() == Some(l.layer.name()))
                .unwrap();
            let prim = mesh.primitives().next().unwrap();
            let r = prim.reader(|b| Some(&buffers[b.index()]));
            let uv: Vec<[f32; 2]> = r.read_tex_coords(0).unwrap().into_f32().collect();
            assert!(uv == l.mesh.uvs, "{}: TEXCOORD_0 differs", l.layer.name());
            let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
            assert_eq!(pos, l.mesh.positions);
        }
    });
}

#[test]
fn an_atlas_needs_a_triangle_budget() {
    let opts = GenerateOptions {
        atlas: Some(AtlasOptions::default()),
        triangles: TriangleBudget::parse("body=40000,cloth=40000").unwrap(),
        ..Default::default()
    };
    let e = opts.validate().unwrap_err();
    assert!(matches!(e, stdgen::Error::InvalidArgument(_)), "{e:?}");
    assert!(e.to_string().contains("'hair'"), "{e}");
    let opts = GenerateOptions {
        triangles: TriangleBudget::game(),
        ..opts
    };
    assert!(opts.validate().is_ok());
    let bad = GenerateOptions {
        atlas: Some(AtlasOptions {
            texture_size: 4100,
            ..Default::default()
        }),
        ..opts
    };
    assert!(bad.validate().unwrap_err().to_string().contains("4100"));
}

fn run_cli(out: &std::path::Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(["generate", "--grid", "128x128x192", "--out"])
        .arg(out)
        .args(args)
        .env("STDGEN_VALIDATION", "0")
        .output()
        .unwrap()
}

#[test]
fn cli_texture_size() {
    let dir = std::env::temp_dir().join(format!("stdgen-atlas-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("atlas.glb");

    // Refused before any work, naming the value. With --no-textures the atlas's own rules apply (the bake
    // takes any size in 16..=4096 and makes its atlas at a multiple of 4, at least 64).
    for (size, why) in [
        ("102", "multiple of 4"),
        ("32", "out of range"),
        ("8192", "out of range"),
    ] {
        let r = run_cli(&out, &["--texture-size", size, "--no-textures"]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{size}: {err}");
        assert!(err.contains(size) && err.contains(why), "{err}");
        assert!(!out.exists());
    }
    let r = run_cli(&out, &["--texture-size", "512", "--triangles", "full"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("triangle budget"), "{err}");

    // No --triangles: the game budgets.
    let r = run_cli(&out, &["--texture-size", "512"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("atlas"), "{err}");
    let (doc, buffers, _) = gltf::import(&out).unwrap();
    let mut names = Vec::new();
    for mesh in doc.meshes() {
        let prim = mesh.primitives().next().unwrap();
        let r = prim.reader(|b| Some(&buffers[b.index()]));
        let uv: Vec<[f32; 2]> = r
            .read_tex_coords(0)
            .expect("TEXCOORD_0")
            .into_f32()
            .collect();
        assert_eq!(uv.len(), r.read_positions().unwrap().count());
        assert!(uv.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
        let tris = prim.indices().unwrap().count() / 3;
        assert!(tris <= 40_000, "{:?}: {tris}", mesh.name());
        names.push(mesh.name().unwrap().to_string());
    }
    assert_eq!(names, ["body", "cloth", "hair"]);

    // The Khronos validator, where it is installed (scripts/setup installs it).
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
