//! Simplification to a triangle budget and GPU-friendly ordering, with meshoptimizer (the `meshopt`
//! crate): quadric edge collapse that keeps surviving vertices where they were (so their normals and
//! colours stay the fine surface's), open borders locked so layers that meet along a border still meet,
//! then vertex-cache and vertex-fetch order.

use super::Mesh;

/// What [`simplify`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimplifyStats {
    /// Triangles before.
    pub triangles_before: usize,
    /// Triangles after.
    pub triangles_after: usize,
    /// meshoptimizer's error estimate of the result, in model units (a distance).
    pub error: f32,
}

/// Simplifies `mesh` to at most `target_triangles` (0, or a target above the mesh's count, keeps every
/// triangle), then orders triangles for the post-transform vertex cache and vertices for fetch locality.
/// Vertices no triangle uses are dropped, and so is an atlas (`uvs`, `weld`): edge collapses across seams
/// would fold charts over each other, so the atlas is made after simplifying.
pub fn simplify(mesh: &Mesh, target_triangles: usize) -> (Mesh, SimplifyStats) {
    let before = mesh.n_triangles();
    let mut indices = mesh.indices.clone();
    let mut error = 0.0f32;
    if target_triangles > 0 && target_triangles < before && !mesh.positions.is_empty() {
        let positions: &[u8] = bytemuck::cast_slice(&mesh.positions);
        // The adapter only fails on a stride/offset that does not fit, which cannot happen for [f32; 3].
        if let Ok(adapter) = meshopt::VertexDataAdapter::new(positions, 12, 0) {
            let mut rel_error = 0.0f32;
            indices = meshopt::simplify(
                &mesh.indices,
                &adapter,
                target_triangles * 3,
                // No error bound: the budget decides.
                f32::MAX,
                meshopt::SimplifyOptions::LockBorder,
                Some(&mut rel_error),
            );
            error = rel_error * meshopt::simplify_scale(&adapter);
        }
    }
    let n = mesh.positions.len();
    let indices = meshopt::optimize_vertex_cache(&indices, n);
    // Vertex order of first use; unused vertices are dropped.
    let mut remap = vec![u32::MAX; n];
    let mut out = Mesh::default();
    for &v in &indices {
        if remap[v as usize] == u32::MAX {
            remap[v as usize] = out.positions.len() as u32;
            out.positions.push(mesh.positions[v as usize]);
            out.normals.push(mesh.normals[v as usize]);
            out.colors.push(mesh.colors[v as usize]);
        }
        out.indices.push(remap[v as usize]);
    }
    let stats = SimplifyStats {
        triangles_before: before,
        triangles_after: out.n_triangles(),
        error,
    };
    (out, stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A UV sphere of `rings` x `segments` quads.
    fn sphere(rings: usize, segments: usize) -> Mesh {
        let mut m = Mesh::default();
        for r in 0..=rings {
            let th = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..segments {
                let ph = 2.0 * std::f32::consts::PI * s as f32 / segments as f32;
                let p = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
                m.positions.push(p);
                m.normals.push(p);
                m.colors.push([p[0].abs(), p[1].abs(), p[2].abs(), 1.0]);
            }
        }
        let id = |r: usize, s: usize| (r * segments + s % segments) as u32;
        for r in 0..rings {
            for s in 0..segments {
                let (a, b, c, d) = (id(r, s), id(r, s + 1), id(r + 1, s), id(r + 1, s + 1));
                m.indices.extend([a, c, b, b, c, d]);
            }
        }
        m
    }

    #[test]
    fn simplified_sphere_meets_the_budget_and_stays_on_the_surface() {
        let m = sphere(60, 80);
        let (s, st) = simplify(&m, 1000);
        assert_eq!(st.triangles_before, m.n_triangles());
        assert!(
            st.triangles_after <= 1000 && st.triangles_after > 500,
            "{st:?}"
        );
        assert_eq!(s.n_triangles(), st.triangles_after);
        assert!(st.error > 0.0 && st.error < 0.05, "{st:?}");
        // Surviving vertices are original vertices with their attributes.
        for (i, p) in s.positions.iter().enumerate() {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!((r - 1.0).abs() < 1e-5, "vertex {i} off the sphere: {r}");
            assert_eq!(s.normals[i], *p);
        }
        assert!(s.indices.iter().all(|&i| (i as usize) < s.positions.len()));
    }

    #[test]
    fn simplifying_drops_an_atlas() {
        let mut m = sphere(10, 12);
        m.uvs = vec![[0.5; 2]; m.positions.len()];
        m.weld = (0..m.positions.len() as u32).collect();
        for target in [0, 100] {
            let (s, _) = simplify(&m, target);
            assert!(s.uvs.is_empty() && s.weld.is_empty(), "budget {target}");
        }
    }

    #[test]
    fn zero_budget_keeps_every_triangle() {
        let m = sphere(10, 12);
        let (s, st) = simplify(&m, 0);
        assert_eq!(st.triangles_after, m.n_triangles());
        assert_eq!(st.error, 0.0);
        // The same triangles (as position triples in the same winding), only reordered.
        let key = |mesh: &Mesh| {
            let mut k: Vec<[[u32; 3]; 3]> = mesh
                .indices
                .chunks_exact(3)
                .map(|t| {
                    let tri =
                        [t[0], t[1], t[2]].map(|v| mesh.positions[v as usize].map(f32::to_bits));
                    let i = (0..3).min_by_key(|&i| tri[i]).unwrap();
                    [tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]]
                })
                .collect();
            k.sort_unstable();
            k
        };
        assert_eq!(key(&s), key(&m));
    }
}
