//! The mesh quality measures the tests and benchmarks rely on (`tests/support/quality.rs`), checked on
//! shapes with known answers.

mod support;

use stdgen::field::reference::SplitMix64;
use support::quality::*;

fn tetrahedron() -> (Vec<[f32; 3]>, Vec<u32>) {
    let p = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    // Outward (counter-clockwise seen from outside).
    let i = vec![0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];
    (p, i)
}

fn cube() -> (Vec<[f32; 3]>, Vec<u32>) {
    let mut p = Vec::new();
    for k in 0..8u32 {
        p.push([(k & 1) as f32, ((k >> 1) & 1) as f32, ((k >> 2) & 1) as f32]);
    }
    // Two outward triangles per face.
    let quads = [
        [0, 2, 3, 1], // z = 0
        [4, 5, 7, 6], // z = 1
        [0, 1, 5, 4], // y = 0
        [2, 6, 7, 3], // y = 1
        [0, 4, 6, 2], // x = 0
        [1, 3, 7, 5], // x = 1
    ];
    let mut i = Vec::new();
    for q in quads {
        i.extend_from_slice(&[q[0], q[1], q[2], q[0], q[2], q[3]]);
    }
    (p, i)
}

fn octahedron() -> (Vec<[f32; 3]>, Vec<u32>) {
    let p = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let i = vec![
        0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5,
    ];
    (p, i)
}

#[test]
fn tetrahedron_is_closed_manifold() {
    let (_, i) = tetrahedron();
    let r = closed_and_manifold(&i);
    assert!(r.is_closed_manifold(), "{r:?}");
    assert_eq!(r.n_edges, 6);
    let (_, i) = cube();
    assert!(closed_and_manifold(&i).is_closed_manifold());
}

#[test]
fn open_quad_has_four_boundary_edges() {
    let r = closed_and_manifold(&[0, 1, 2, 0, 2, 3]);
    assert_eq!(r.boundary_edges, 4);
    assert_eq!(r.n_edges, 5);
    assert!(!r.is_closed_manifold());
}

#[test]
fn flipped_triangle_is_misoriented() {
    let (_, mut i) = tetrahedron();
    i.swap(0, 1);
    let r = closed_and_manifold(&i);
    assert_eq!(r.misoriented_edges, 3, "{r:?}");
    assert_eq!(r.boundary_edges, 0);
}

#[test]
fn fins_and_pinches_are_non_manifold() {
    // Three triangles on one edge.
    let r = closed_and_manifold(&[0, 1, 2, 1, 0, 3, 0, 1, 4]);
    assert_eq!(r.non_manifold_edges, 1, "{r:?}");
    // Two tetrahedra sharing only vertex 0.
    let (_, a) = tetrahedron();
    let mut i = a.clone();
    i.extend(a.iter().map(|&v| if v == 0 { 0 } else { v + 3 }));
    let r = closed_and_manifold(&i);
    assert_eq!(r.boundary_edges, 0);
    assert_eq!(r.non_manifold_vertices, 1, "{r:?}");
    // Degenerate triangles are counted and skipped.
    let r = closed_and_manifold(&[0, 0, 1]);
    assert_eq!(r.degenerate_triangles, 1);
}

#[test]
fn winding_number_is_one_inside_zero_outside() {
    for (p, i, inside, outside) in [
        {
            let (p, i) = cube();
            (
                p,
                i,
                vec![[0.5, 0.5, 0.5], [0.1, 0.9, 0.2]],
                vec![[1.5, 0.5, 0.5], [-3.0, 2.0, 7.0]],
            )
        },
        {
            let (p, i) = octahedron();
            (
                p,
                i,
                vec![[0.0, 0.0, 0.0], [0.3, 0.3, 0.3]],
                vec![[0.5, 0.5, 0.5], [2.0, 0.0, 0.0]],
            )
        },
    ] {
        let (w_in, w_out) = (
            winding_numbers(&p, &i, &inside),
            winding_numbers(&p, &i, &outside),
        );
        assert_eq!(w_in.len(), inside.len(), "one winding number per query");
        assert_eq!(w_out.len(), outside.len(), "one winding number per query");
        for (q, w) in inside.iter().zip(w_in) {
            assert!((w - 1.0).abs() < 1e-9, "inside {q:?}: {w}");
        }
        for (q, w) in outside.iter().zip(w_out) {
            assert!(w.abs() < 1e-9, "outside {q:?}: {w}");
        }
    }
    // Reversed orientation flips the sign.
    let (p, mut i) = cube();
    for t in i.chunks_exact_mut(3) {
        t.swap(1, 2);
    }
    let w = winding_numbers(&p, &i, &[[0.5, 0.5, 0.5]]);
    assert!((w[0] + 1.0).abs() < 1e-9);
}

#[test]
fn surface_samples_cover_the_cube_by_area() {
    let (p, i) = cube();
    let s = sample_mesh_surface(&p, &i, 6000, 7);
    assert_eq!(s.len(), 6000);
    let mut per_face = [0usize; 6];
    for q in &s {
        // Each sample lies on a face: one coordinate is 0 or 1.
        let face = (0..3)
            .find_map(|a| {
                if q[a].abs() < 1e-6 {
                    Some(2 * a)
                } else if (q[a] - 1.0).abs() < 1e-6 {
                    Some(2 * a + 1)
                } else {
                    None
                }
            })
            .expect("sample off the surface");
        per_face[face] += 1;
    }
    for c in per_face {
        assert!((850..1150).contains(&c), "{per_face:?}");
    }
    assert_eq!(s, sample_mesh_surface(&p, &i, 6000, 7));
}

#[test]
fn kd_tree_matches_brute_force() {
    let mut rng = SplitMix64(3);
    let pts: Vec<[f32; 3]> = (0..3000)
        .map(|_| [rng.next_f32(), rng.next_f32(), rng.next_f32()])
        .collect();
    let tree = KdTree::new(&pts);
    for _ in 0..300 {
        let q = [
            rng.next_f32() * 1.4 - 0.2,
            rng.next_f32() * 1.4 - 0.2,
            rng.next_f32() * 1.4 - 0.2,
        ];
        let brute = pts
            .iter()
            .map(|p| {
                dot(
                    sub(*p, [q[0] as f64, q[1] as f64, q[2] as f64]),
                    sub(*p, [q[0] as f64, q[1] as f64, q[2] as f64]),
                )
            })
            .fold(f64::INFINITY, f64::min)
            .sqrt();
        assert_eq!(tree.nearest_distance(q), brute);
    }
}

#[test]
fn chamfer_and_f1_on_shifted_lattice() {
    let mut gt = Vec::new();
    for x in 0..10 {
        for y in 0..10 {
            for z in 0..10 {
                gt.push([x as f32, y as f32, z as f32]);
            }
        }
    }
    let pred: Vec<[f32; 3]> = gt.iter().map(|p| [p[0] + 0.1, p[1], p[2]]).collect();
    let m = chamfer_f1(&pred, &gt, 0.2);
    assert!((m.chamfer - 0.1).abs() < 1e-6, "{m:?}");
    assert_eq!((m.precision, m.recall, m.f1), (1.0, 1.0, 1.0));
    let m = chamfer_f1(&pred, &gt, 0.05);
    assert_eq!(m.f1, 0.0);
    // Half the ground truth missing from the prediction: precision 1, recall 1/2, F1 2/3.
    let half: Vec<[f32; 3]> = gt.iter().copied().filter(|p| p[0] < 5.0).collect();
    let m = chamfer_f1(&half, &gt, 0.01);
    assert_eq!(m.precision, 1.0);
    assert_eq!(m.recall, 0.5);
    assert!((m.f1 - 2.0 / 3.0).abs() < 1e-12);
    // Missing points are 1..5 away from the nearest kept one (x = 5..9 -> 1..5): mean 3 over half.
    assert!((m.gt_to_pred - 1.5).abs() < 1e-9, "{m:?}");
    assert_eq!(m.pred_to_gt, 0.0);
    assert!((m.chamfer - 0.75).abs() < 1e-9);
}
