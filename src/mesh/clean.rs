//! Clean-up after extraction: FlexiCubes leaves closed islands nobody can see (sub-voxel bubbles, specks of
//! a layer where the semantics flicker, and cavities enclosed inside a shell's wall) and dual vertices no
//! triangle uses. Removing whole connected components drops them without opening any surface: every
//! component kept is kept whole, so a closed body stays closed and the cloth shell stays hollow.

use super::Mesh;

/// What [`remove_islands`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanStats {
    /// Connected components (sharing vertices) before.
    pub components_before: usize,
    /// Components kept.
    pub components_after: usize,
    /// Triangles removed with the small components.
    pub triangles_removed: usize,
    /// Vertices dropped (in removed components, or used by no triangle).
    pub vertices_removed: usize,
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// Connected component of every vertex (vertices sharing a triangle are connected), as the smallest
/// vertex index of the component, and the number of components that hold a triangle.
pub fn components(mesh: &Mesh) -> (Vec<u32>, usize) {
    let n = mesh.positions.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for t in mesh.indices.chunks_exact(3) {
        for &v in &t[1..] {
            let (a, b) = (find(&mut parent, t[0]), find(&mut parent, v));
            if a != b {
                // The smaller index becomes the root, so labels do not depend on the union order.
                let (lo, hi) = (a.min(b), a.max(b));
                parent[hi as usize] = lo;
            }
        }
    }
    let label: Vec<u32> = (0..n as u32).map(|v| find(&mut parent, v)).collect();
    let mut used: Vec<u32> = mesh.indices.iter().map(|&v| label[v as usize]).collect();
    used.sort_unstable();
    used.dedup();
    (label, used.len())
}

/// Generalised winding number of the triangles `tris` of `mesh` around `q` (about 1 inside a closed,
/// outward-oriented surface, 0 outside), in f64.
fn winding(mesh: &Mesh, tris: &[[u32; 3]], q: [f32; 3]) -> f64 {
    let q = q.map(f64::from);
    let sub = |v: u32| {
        let p = mesh.positions[v as usize];
        [p[0] as f64 - q[0], p[1] as f64 - q[1], p[2] as f64 - q[2]]
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let norm = |a: [f64; 3]| dot(a, a).sqrt();
    let mut omega = 0.0;
    for t in tris {
        let (a, b, c) = (sub(t[0]), sub(t[1]), sub(t[2]));
        let (la, lb, lc) = (norm(a), norm(b), norm(c));
        let bc = [
            b[1] * c[2] - b[2] * c[1],
            b[2] * c[0] - b[0] * c[2],
            b[0] * c[1] - b[1] * c[0],
        ];
        let den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la;
        omega += 2.0 * dot(a, bc).atan2(den);
    }
    omega / (4.0 * std::f64::consts::PI)
}

/// Removes every connected component whose bounding-box diagonal is below `min_extent` (model units) or
/// that lies inside another kept component (an enclosed cavity: winding number above one half at its
/// first triangle's centroid), and every vertex no kept triangle uses. Kept triangles and vertices keep
/// their order.
pub fn remove_islands(mesh: &Mesh, min_extent: f32) -> (Mesh, CleanStats) {
    let n = mesh.positions.len();
    let (label, n_components) = components(mesh);
    let mut lo = vec![[f32::INFINITY; 3]; n];
    let mut hi = vec![[f32::NEG_INFINITY; 3]; n];
    for &v in &mesh.indices {
        let (c, p) = (label[v as usize] as usize, mesh.positions[v as usize]);
        for a in 0..3 {
            lo[c][a] = lo[c][a].min(p[a]);
            hi[c][a] = hi[c][a].max(p[a]);
        }
    }
    let big = |c: usize| {
        let d: f32 = (0..3).map(|a| (hi[c][a] - lo[c][a]).powi(2)).sum();
        d.sqrt() >= min_extent
    };
    // Components large enough, by their first triangle; then those inside another one are dropped too.
    let mut first: std::collections::BTreeMap<usize, [u32; 3]> = std::collections::BTreeMap::new();
    for t in mesh.indices.chunks_exact(3) {
        let c = label[t[0] as usize] as usize;
        if big(c) {
            first.entry(c).or_insert([t[0], t[1], t[2]]);
        }
    }
    let mut enclosed = std::collections::BTreeSet::new();
    if first.len() > 1 {
        for (&c, t) in &first {
            let others: Vec<[u32; 3]> = mesh
                .indices
                .chunks_exact(3)
                .filter(|u| {
                    let d = label[u[0] as usize] as usize;
                    d != c && first.contains_key(&d)
                })
                .map(|u| [u[0], u[1], u[2]])
                .collect();
            let p = t.map(|v| mesh.positions[v as usize]);
            let q = [0, 1, 2].map(|a| (p[0][a] + p[1][a] + p[2][a]) / 3.0);
            if winding(mesh, &others, q).abs() > 0.5 {
                enclosed.insert(c);
            }
        }
    }
    let keep_component = |c: usize| big(c) && !enclosed.contains(&c);
    let mut used = vec![false; n];
    let mut kept_components = std::collections::BTreeSet::new();
    let mut removed = 0;
    for t in mesh.indices.chunks_exact(3) {
        let c = label[t[0] as usize] as usize;
        if keep_component(c) {
            kept_components.insert(c);
            t.iter().for_each(|&v| used[v as usize] = true);
        } else {
            removed += 1;
        }
    }
    // Kept vertices in their original order.
    let mut remap = vec![u32::MAX; n];
    let mut out = Mesh::default();
    for v in (0..n).filter(|&v| used[v]) {
        remap[v] = out.positions.len() as u32;
        out.positions.push(mesh.positions[v]);
        out.normals.push(mesh.normals[v]);
        out.colors.push(mesh.colors[v]);
        // Whole components go, and charts never span components, so an atlas stays valid.
        if !mesh.uvs.is_empty() {
            out.uvs.push(mesh.uvs[v]);
        }
        if !mesh.weld.is_empty() {
            out.weld.push(mesh.weld[v]);
        }
    }
    for t in mesh.indices.chunks_exact(3) {
        if keep_component(label[t[0] as usize] as usize) {
            out.indices.extend(t.iter().map(|&v| remap[v as usize]));
        }
    }
    let stats = CleanStats {
        components_before: n_components,
        components_after: kept_components.len(),
        triangles_removed: removed,
        vertices_removed: n - out.positions.len(),
    };
    (out, stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed tetrahedron of edge `s` at `o`.
    fn tetra(m: &mut Mesh, o: [f32; 3], s: f32) {
        let b = m.positions.len() as u32;
        for p in [[0.0, 0.0, 0.0], [s, 0.0, 0.0], [0.0, s, 0.0], [0.0, 0.0, s]] {
            m.positions.push([o[0] + p[0], o[1] + p[1], o[2] + p[2]]);
            m.normals.push([0.0, 0.0, 1.0]);
            m.colors.push([1.0; 4]);
        }
        m.indices
            .extend([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3].map(|i| b + i));
    }

    #[test]
    fn small_components_go_whole_and_large_ones_stay_whole() {
        let mut m = Mesh::default();
        tetra(&mut m, [0.0; 3], 1.0);
        tetra(&mut m, [5.0, 0.0, 0.0], 0.01);
        tetra(&mut m, [-5.0, 0.0, 0.0], 0.5);
        // An unused vertex.
        m.positions.push([9.0; 3]);
        m.normals.push([0.0; 3]);
        m.colors.push([0.0; 4]);
        let (out, st) = remove_islands(&m, 0.1);
        assert_eq!(st.components_before, 3);
        assert_eq!(st.components_after, 2);
        assert_eq!(st.triangles_removed, 4);
        assert_eq!(st.vertices_removed, 5);
        assert_eq!(out.indices.len(), 24);
        assert_eq!(out.positions.len(), 8);
        assert_eq!(&out.positions[..4], &m.positions[..4]);
        assert_eq!(&out.positions[4..], &m.positions[8..12]);
        assert_eq!(&out.indices[..12], &m.indices[..12]);
        // Nothing small: only the unused vertex goes.
        let (out, st) = remove_islands(&m, 0.0);
        assert_eq!(
            (
                st.components_after,
                st.triangles_removed,
                st.vertices_removed
            ),
            (3, 0, 1)
        );
        assert_eq!(out.indices.len(), m.indices.len());
    }

    #[test]
    fn uvs_and_weld_follow_their_vertices() {
        let mut m = Mesh::default();
        tetra(&mut m, [0.0; 3], 1.0);
        tetra(&mut m, [5.0, 0.0, 0.0], 0.01);
        tetra(&mut m, [-5.0, 0.0, 0.0], 0.5);
        m.uvs = (0..12).map(|i| [i as f32 / 12.0, 0.5]).collect();
        m.weld = (0..12).map(|i| 100 + i).collect();
        let (out, _) = remove_islands(&m, 0.1);
        assert_eq!(out.uvs, [&m.uvs[..4], &m.uvs[8..]].concat());
        assert_eq!(out.weld, [&m.weld[..4], &m.weld[8..]].concat());
        // Without an atlas, none is made up.
        m.uvs.clear();
        m.weld.clear();
        let (out, _) = remove_islands(&m, 0.1);
        assert!(out.uvs.is_empty() && out.weld.is_empty());
    }

    #[test]
    fn a_cavity_inside_another_component_goes() {
        let mut m = Mesh::default();
        tetra(&mut m, [0.0; 3], 3.0);
        // Large enough, but inside the first one.
        tetra(&mut m, [0.2, 0.2, 0.2], 0.5);
        // Outside, as large.
        tetra(&mut m, [5.0, 0.0, 0.0], 0.5);
        let (out, st) = remove_islands(&m, 0.1);
        assert_eq!((st.components_before, st.components_after), (3, 2));
        assert_eq!(out.positions.len(), 8);
        assert_eq!(&out.positions[4..], &m.positions[8..]);
    }
}
