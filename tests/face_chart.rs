//! The body layer's face chart and the per-vertex classes, on the analytic reference character (small
//! grid, 512² atlas): every render vertex's class equals the CPU field's argmax there; the face chart is
//! one island of front-facing face-skin triangles whose UVs are exactly the front camera's orthographic
//! projection (the affine map checked on every vertex), at twice the rest's texel density, its border
//! vertices split from the rest, no texel covered twice, every UV in [0, 1].

// Test loops index several arrays by vertex.
#![allow(clippy::needless_range_loop)]

mod support;

use stdgen::field::{Field, FieldSample, Layer, ReferenceCharacter, CLASS_FACE};
use stdgen::mesh::atlas::{FACE_CHART_DENSITY, FACE_CHART_MIN_FACING};
use stdgen::pipeline::bake::{output_to_model, TextureOptions};
use stdgen::pipeline::{self, CharacterLayer, GenerateOptions, TriangleBudget};
use support::gpu::with_gpu;

const SIZE: u32 = 512;

fn options(face: bool) -> GenerateOptions {
    GenerateOptions {
        grid: [64, 64, 96],
        layers: vec![Layer::Body],
        triangles: TriangleBudget {
            per_level: [8000; 5],
        },
        atlas: Some(
            TextureOptions {
                size: SIZE,
                gutter: 8,
            }
            .atlas(),
        ),
        face,
        ..Default::default()
    }
}

fn facing(l: &CharacterLayer, t: usize) -> f32 {
    let m = &l.mesh;
    let p = [0, 1, 2].map(|k| m.positions[m.indices[3 * t + k] as usize]);
    let e1 = [0, 1, 2].map(|a| p[1][a] - p[0][a]);
    let e2 = [0, 1, 2].map(|a| p[2][a] - p[0][a]);
    let c = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    c[2] / (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
}

/// Texels (centres) covered by each triangle, counted per texel.
fn coverage(l: &CharacterLayer, tris: impl Iterator<Item = usize>) -> Vec<u8> {
    let s = SIZE as usize;
    let mut count = vec![0u8; s * s];
    let m = &l.mesh;
    for t in tris {
        let q = [0, 1, 2].map(|k| m.uvs[m.indices[3 * t + k] as usize].map(|x| x * SIZE as f32));
        let area =
            (q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]);
        if area.abs() < 1e-9 {
            continue;
        }
        let lo = [0, 1].map(|a| q.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min));
        let hi = [0, 1].map(|a| q.iter().map(|p| p[a]).fold(f32::NEG_INFINITY, f32::max));
        for y in (lo[1].floor().max(0.0) as usize)..(hi[1].ceil() as usize).min(s) {
            for x in (lo[0].floor().max(0.0) as usize)..(hi[0].ceil() as usize).min(s) {
                let c = [x as f32 + 0.5, y as f32 + 0.5];
                let e = |a: [f32; 2], b: [f32; 2]| {
                    ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])) * area.signum()
                };
                // Strictly inside (texel centres exactly on an edge are left out on both sides).
                if e(q[0], q[1]) > 1e-4 && e(q[1], q[2]) > 1e-4 && e(q[2], q[0]) > 1e-4 {
                    count[y * s + x] = count[y * s + x].saturating_add(1);
                }
            }
        }
    }
    count
}

#[test]
fn face_chart_and_vertex_classes_on_the_reference_character() {
    with_gpu(|gpu| {
        let rc = ReferenceCharacter::new();
        let t0 = std::time::Instant::now();
        let c = pipeline::generate(gpu, &rc, &options(true), &mut |_, _| true).unwrap();
        eprintln!("generate: {:.1} s", t0.elapsed().as_secs_f64());
        let l = &c.layers[0];
        let m = &l.mesh;
        let nv = m.positions.len();
        let nt = m.n_triangles();
        assert!(nt > 4000, "{nt} triangles");

        // Per-vertex classes: the GPU's argmax equals the CPU field's wherever the top two differ.
        assert_eq!(l.classes.len(), nv);
        let pts: Vec<[f32; 3]> = m.positions.iter().map(|&p| output_to_model(p)).collect();
        let mut s = vec![FieldSample::default(); nv];
        rc.eval_points_cpu(&pts, &mut s);
        let (mut same, mut ties) = (0, 0);
        for v in 0..nv {
            let p = s[v].semantics;
            let mut order = [0usize, 1, 2, 3];
            order.sort_by(|&a, &b| p[b].total_cmp(&p[a]).then(a.cmp(&b)));
            if l.classes[v] as usize == order[0] {
                same += 1;
            } else if p[order[0]] - p[order[1]] < 1e-3 {
                ties += 1;
            } else {
                panic!(
                    "vertex {v}: class {} on the GPU, {} on the CPU ({p:?})",
                    l.classes[v], order[0]
                );
            }
        }
        let face_vertices = l
            .classes
            .iter()
            .filter(|&&c| c as usize == CLASS_FACE)
            .count();
        eprintln!("classes: {same} equal, {ties} near-ties; {face_vertices} face-skin vertices");
        assert!(face_vertices > 100, "{face_vertices} face-skin vertices");

        // The chart: front-facing face-skin triangles.
        let chart = l.face_chart.as_ref().expect("a face chart");
        let mut in_chart = vec![false; nt];
        for &t in &chart.triangles {
            let t = t as usize;
            in_chart[t] = true;
            assert!(
                facing(l, t) > FACE_CHART_MIN_FACING,
                "triangle {t} faces away"
            );
            for k in 0..3 {
                let v = m.indices[3 * t + k] as usize;
                assert_eq!(l.classes[v] as usize, CLASS_FACE, "triangle {t} vertex {v}");
            }
        }
        assert!(
            chart.triangles.len() > 100,
            "{} chart triangles",
            chart.triangles.len()
        );
        // One island, connected through its own render vertices.
        let mut parent: Vec<usize> = (0..nv).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        for &t in &chart.triangles {
            let v = [0, 1, 2].map(|k| m.indices[3 * t as usize + k] as usize);
            for k in 1..3 {
                let (a, b) = (find(&mut parent, v[0]), find(&mut parent, v[k]));
                parent[a] = b;
            }
        }
        let mut roots = std::collections::BTreeSet::new();
        let mut chart_vertex = vec![false; nv];
        for &t in &chart.triangles {
            for k in 0..3 {
                let v = m.indices[3 * t as usize + k] as usize;
                chart_vertex[v] = true;
                roots.insert(find(&mut parent, v));
            }
        }
        assert_eq!(roots.len(), 1, "the face chart is {} islands", roots.len());
        // Border vertices are split: no render vertex is shared with a triangle outside the chart.
        for t in (0..nt).filter(|&t| !in_chart[t]) {
            for k in 0..3 {
                let v = m.indices[3 * t + k] as usize;
                assert!(
                    !chart_vertex[v],
                    "vertex {v} is in the chart and in triangle {t}"
                );
            }
        }
        // The UVs are the front projection: uv = (s x + a, b - s y) on every chart vertex.
        let mut worst = 0f32;
        for v in (0..nv).filter(|&v| chart_vertex[v]) {
            let p = m.positions[v];
            let want = [
                chart.scale * p[0] + chart.offset[0],
                chart.offset[1] - chart.scale * p[1],
            ];
            for a in 0..2 {
                worst = worst.max((m.uvs[v][a] - want[a]).abs());
            }
            let r = chart.rect;
            assert!(
                m.uvs[v][0] >= r[0] - 1e-6
                    && m.uvs[v][0] <= r[2] + 1e-6
                    && m.uvs[v][1] >= r[1] - 1e-6
                    && m.uvs[v][1] <= r[3] + 1e-6,
                "vertex {v} at {:?} is outside the chart's square {r:?}",
                m.uvs[v]
            );
        }
        assert!(worst < 1e-6, "chart UVs off the projection by {worst}");
        assert!(
            ((chart.rect[2] - chart.rect[0]) - (chart.rect[3] - chart.rect[1])).abs() < 1e-6,
            "the chart's region {:?} is not square",
            chart.rect
        );
        // Texel density: the chart's UV units per model unit against the rest's.
        let st = l.atlas.unwrap();
        let ratio = chart.scale * SIZE as f32 / st.texels_per_unit;
        eprintln!(
            "chart: {} triangles, square {:?} ({:.0} texels), density {ratio:.3} x the rest's; {} charts, utilisation {:.3}",
            chart.triangles.len(),
            chart.rect,
            (chart.rect[2] - chart.rect[0]) * SIZE as f32,
            st.charts,
            st.utilisation
        );
        assert!(
            (ratio - FACE_CHART_DENSITY).abs() < 0.05 * FACE_CHART_DENSITY,
            "face chart density {ratio} x the rest's, not {FACE_CHART_DENSITY}"
        );
        // UVs in [0, 1]; no texel covered twice (chart against rest, and within each).
        for (v, uv) in m.uvs.iter().enumerate() {
            assert!(
                (0.0..=1.0).contains(&uv[0]) && (0.0..=1.0).contains(&uv[1]),
                "vertex {v} UV {uv:?}"
            );
        }
        let face = coverage(l, chart.triangles.iter().map(|&t| t as usize));
        let rest = coverage(l, (0..nt).filter(|&t| !in_chart[t]));
        let both = (0..face.len())
            .filter(|&k| face[k] > 0 && rest[k] > 0)
            .count();
        let twice_face = face.iter().filter(|&&c| c > 1).count();
        let twice_rest = rest.iter().filter(|&&c| c > 1).count();
        let face_texels = face.iter().filter(|&&c| c > 0).count();
        eprintln!(
            "coverage: {face_texels} face texels; {both} shared with the rest, {twice_face} twice in the face, {twice_rest} twice in the rest"
        );
        assert_eq!(
            both, 0,
            "{both} texels covered by the face chart and the rest"
        );
        assert_eq!(
            twice_face, 0,
            "{twice_face} texels covered twice by the face chart"
        );
        assert_eq!(
            twice_rest, 0,
            "{twice_rest} texels covered twice by the rest"
        );
        // The front of the head (output x 0, y 0.64: the reference face camera's centre) is in the chart.
        let uv = chart.uv([0.0, 0.64, 0.0]);
        let r = chart.rect;
        assert!(
            uv[0] > r[0] && uv[0] < r[2] && uv[1] > r[1] && uv[1] < r[3],
            "{uv:?} in {r:?}"
        );

        // Without the face option the layer has no chart.
        let plain = pipeline::generate(gpu, &rc, &options(false), &mut |_, _| true).unwrap();
        assert!(plain.layers[0].face_chart.is_none());
        assert_eq!(
            plain.layers[0].classes.len(),
            plain.layers[0].mesh.positions.len()
        );
    });
}
