//! Topology properties of the CPU FlexiCubes on analytic fields.

use std::collections::HashMap;

use stdgen::extract::cpu::dense_flexicubes::{self as flexicubes, FlexiMesh};
use stdgen::extract::dmc_table::{is_ambiguous, CubeFace, DmcTable};
use stdgen::field::GridSpec;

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
fn noisy_field_with_ambiguous_cubes_stays_manifold() {
    // Independent random signs produce every configuration, C16/C19 neighbour pairs included. The outer
    // shell is forced outside so the surface is closed.
    let spec = GridSpec::stdgen([12, 12, 12]);
    for (seed, p_inside) in [(1u64, 0.5f64), (2, 0.7), (3, 0.3)] {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut next = || {
            // splitmix64
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let pos: Vec<[f32; 3]> = (0..spec.n_vertices())
            .map(|v| spec.vertex_position(spec.vertex_coord(v)))
            .collect();
        let sdf: Vec<f32> = (0..spec.n_vertices())
            .map(|v| {
                let u = next();
                let i = spec.vertex_coord(v);
                let shell = (0..3).any(|a| i[a] == 0 || i[a] == spec.res[a]);
                let mag = 0.05 + u as f32;
                if !shell && u < p_inside {
                    -mag
                } else {
                    mag
                }
            })
            .collect();
        let (n_ambiguous, n_inverted) = count_ambiguous(&spec, &sdf);
        let name = format!("noise seed {seed} p {p_inside}");
        println!("{name}: {n_ambiguous} cubes with an ambiguous face, {n_inverted} inverted C16/C19 cubes");
        assert!(
            n_ambiguous > 0 && n_inverted > 0,
            "{name}: test field too tame"
        );
        let mesh = flexicubes::extract_dense(spec, &pos, &sdf, None).unwrap();
        check_closed_oriented(&name, &mesh);
    }
}

/// Cubes with at least one ambiguous face, and C16/C19 cubes whose neighbour across it is one too.
fn count_ambiguous(spec: &GridSpec, sdf: &[f32]) -> (usize, usize) {
    let t = DmcTable::reference();
    let config = |c: [u32; 3]| -> u8 {
        (0..8).fold(0u8, |acc, k| {
            let v = spec.vertex_index(GridSpec::cube_corner(c, k));
            acc | (u8::from(sdf[v as usize] < 0.0) << k)
        })
    };
    let (mut amb, mut inv) = (0, 0);
    for ci in 0..spec.n_cubes() {
        let c = spec.cube_coord(ci);
        let cfg = config(c);
        amb += usize::from(CubeFace::all().iter().any(|&f| is_ambiguous(cfg, f)));
        if let Some(face) = t.problem_face(cfg) {
            let o = face.neighbour_offset();
            let n: Vec<i64> = (0..3).map(|a| c[a] as i64 + o[a]).collect();
            if (0..3).all(|a| n[a] >= 0 && n[a] < spec.res[a] as i64) {
                let nc = [n[0] as u32, n[1] as u32, n[2] as u32];
                inv += usize::from(t.problem_face(config(nc)).is_some());
            }
        }
    }
    (amb, inv)
}
