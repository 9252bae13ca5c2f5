//! Topology properties of the CPU FlexiCubes on analytic fields.

use std::collections::HashMap;

use stdgen::extract::cpu::flexicubes::{self, FlexiMesh};
use stdgen::extract::GridSpec;

fn lattice(spec: &GridSpec, f: impl Fn([f32; 3]) -> f32) -> (Vec<[f32; 3]>, Vec<f32>) {
    let pos: Vec<[f32; 3]> = (0..spec.n_vertices())
        .map(|v| spec.vertex_position(spec.vertex_coord(v)))
        .collect();
    let sdf = pos.iter().map(|&p| f(p)).collect();
    (pos, sdf)
}

/// Every directed edge appears once and its reverse once: closed, edge-manifold, consistently oriented.
fn check_closed_oriented(name: &str, mesh: &FlexiMesh) -> usize {
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    for f in &mesh.faces {
        assert!(
            f[0] != f[1] && f[1] != f[2] && f[0] != f[2],
            "{name}: degenerate face {f:?}"
        );
        for k in 0..3 {
            *directed.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "{name}: directed edge ({a},{b}) used {n} times");
        assert_eq!(
            directed.get(&(b, a)),
            Some(&1),
            "{name}: edge ({a},{b}) is open"
        );
    }
    directed.len() / 2
}

#[test]
fn sphere_mesh_is_closed_manifold_and_faces_outward() {
    let spec = GridSpec::stdgen([16, 16, 24]);
    let c = [0.03f32, -0.02, 0.05];
    let r = 0.47f32;
    let (pos, sdf) = lattice(&spec, |p| {
        ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - r
    });
    let mesh = flexicubes::extract_dense(spec, &pos, &sdf, None).unwrap();
    assert!(mesh.faces.len() > 100);
    let n_edges = check_closed_oriented("sphere", &mesh);
    let mut used = vec![false; mesh.vertices.len()];
    for f in &mesh.faces {
        for &v in f {
            used[v as usize] = true;
        }
    }
    let n_used = used.iter().filter(|&&u| u).count();
    // A sphere has Euler characteristic 2.
    assert_eq!(n_used as i64 - n_edges as i64 + mesh.faces.len() as i64, 2);
    for f in &mesh.faces {
        let [a, b, d] = f.map(|v| glam::Vec3::from(mesh.vertices[v as usize]));
        let n = (b - a).cross(d - a);
        let out = (a + b + d) / 3.0 - glam::Vec3::from(c);
        assert!(n.dot(out) > 0.0, "face {f:?} points inward");
    }
    for p in &mesh.vertices {
        let d = glam::Vec3::from(*p).distance(glam::Vec3::from(c));
        assert!((d - r).abs() < 0.05, "vertex {p:?} is {d} from the centre");
    }
}

#[test]
fn blobs_with_ambiguous_cubes_stay_manifold() {
    // Nearly touching blobs produce ambiguous faces, including C16/C19 pairs.
    let spec = GridSpec::stdgen([20, 20, 30]);
    let centres: Vec<[f32; 3]> = (0..12)
        .map(|i| {
            let t = i as f32 * 2.399;
            [0.3 * t.cos(), 0.3 * t.sin(), -0.6 + 0.1 * i as f32]
        })
        .collect();
    let (pos, sdf) = lattice(&spec, |p| {
        let s: f32 = centres
            .iter()
            .map(|c| {
                let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
                (-d2 / 0.012).exp()
            })
            .sum();
        0.5 - s
    });
    let mesh = flexicubes::extract_dense(spec, &pos, &sdf, None).unwrap();
    assert!(mesh.faces.len() > 100);
    check_closed_oriented("blobs", &mesh);
}
