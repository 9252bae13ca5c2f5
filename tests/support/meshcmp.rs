//! Order-independent mesh comparison against golden meshes, and the per-vertex values (colours,
//! semantics) compared through the vertex match.

use super::Golden;

/// Largest allowed distance between a vertex and its golden match when the mesh comes from the network
/// (its sdf, deformation and weights within ~1e-6 relative of the original's). FlexiCubes amplifies field
/// errors near small sdf values: measured worst 7.9e-6 (level 1, CPU graph from the images), which the
/// golden config's robustness check anticipates (8.4e-5 of drift for 1e-5 of relative plane noise).
pub const VERTEX_TOL: f32 = 1e-5;

/// The same when the mesh is extracted from the golden grid tensors themselves (replays): only the
/// extraction's own rounding remains. Measured worst 2.5e-7 (CPU, level 2); 1e-6 is 4x that.
pub const REPLAY_VERTEX_TOL: f32 = 1e-6;

/// How a mesh compares with a golden one.
pub struct Comparison {
    pub n_vertices: (usize, usize),
    pub n_faces: (usize, usize),
    pub max_vertex_err: f32,
    pub faces_equal: bool,
    /// Per vertex of the mesh, the golden vertex nearest to it (`u32::MAX` when the golden mesh is empty).
    pub map: Vec<u32>,
}

impl std::fmt::Debug for Comparison {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Comparison")
            .field("n_vertices", &self.n_vertices)
            .field("n_faces", &self.n_faces)
            .field("max_vertex_err", &self.max_vertex_err)
            .field("faces_equal", &self.faces_equal)
            .finish()
    }
}

impl Comparison {
    /// The golden per-vertex values `golden` (one row per golden vertex) reordered to the mesh's vertices.
    pub fn golden_rows<T: Copy>(&self, golden: &[T]) -> Vec<T> {
        assert_eq!(
            golden.len(),
            self.n_vertices.1,
            "one golden row per golden vertex"
        );
        self.map.iter().map(|&j| golden[j as usize]).collect()
    }
}

/// Order-independent comparison: nearest golden vertex per vertex (must be a bijection within tolerance),
/// faces mapped through it, each triangle rotated to start at its smallest index, sorted lists compared.
pub fn compare_meshes(
    vertices: &[[f32; 3]],
    faces: &[[u32; 3]],
    gv: &[[f32; 3]],
    gf: &[[u32; 3]],
) -> Comparison {
    let mut map = vec![u32::MAX; vertices.len()];
    let mut max_err = 0f32;
    let mut used = vec![false; gv.len()];
    let mut bijective = true;
    for (i, p) in vertices.iter().enumerate() {
        let (j, d) = gv
            .iter()
            .enumerate()
            .map(|(j, q)| {
                let d2: f32 = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum();
                (j, d2.sqrt())
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((usize::MAX, f32::INFINITY));
        max_err = max_err.max(d);
        if j != usize::MAX {
            bijective &= !used[j];
            used[j] = true;
            map[i] = j as u32;
        }
    }
    let canon = |f: [u32; 3]| {
        let r = (0..3).min_by_key(|&k| f[k]).unwrap();
        [f[r], f[(r + 1) % 3], f[(r + 2) % 3]]
    };
    let mut mine: Vec<[u32; 3]> = faces
        .iter()
        .map(|f| canon(f.map(|v| map[v as usize])))
        .collect();
    let mut theirs: Vec<[u32; 3]> = gf.iter().map(|&f| canon(f)).collect();
    mine.sort_unstable();
    theirs.sort_unstable();
    Comparison {
        n_vertices: (vertices.len(), gv.len()),
        n_faces: (faces.len(), gf.len()),
        max_vertex_err: max_err,
        faces_equal: bijective && mine == theirs,
        map,
    }
}

pub fn golden_mesh(g: &Golden, prefix: &str) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let v = g.rows::<3>(&format!("{prefix}_mesh_vertices"));
    let f = g
        .i64(&format!("{prefix}_mesh_faces"))
        .chunks_exact(3)
        .map(|c| [c[0] as u32, c[1] as u32, c[2] as u32])
        .collect();
    (v, f)
}

/// Same counts, same faces through the vertex match, vertices within [`VERTEX_TOL`].
pub fn assert_matches(name: &str, c: &Comparison) {
    assert_matches_within(name, c, VERTEX_TOL)
}

/// Same counts, same faces through the vertex match, vertices within `tol`.
pub fn assert_matches_within(name: &str, c: &Comparison, tol: f32) {
    println!("{name}: {c:?} (bound {tol:e})");
    assert_eq!(c.n_vertices.0, c.n_vertices.1, "{name}: vertex count");
    assert_eq!(c.n_faces.0, c.n_faces.1, "{name}: face count");
    assert!(
        c.max_vertex_err <= tol,
        "{name}: max vertex error {} over {tol:e}",
        c.max_vertex_err
    );
    assert!(c.faces_equal, "{name}: face sets differ");
}

/// Triangles of a flat index list.
pub fn triangles(indices: &[u32]) -> Vec<[u32; 3]> {
    assert_eq!(indices.len() % 3, 0, "index count not a multiple of 3");
    indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}

/// The reference's vertex colour byte: `(clamp(rgb, 0, 1) * 255).astype(uint8)` (f32 product, truncation).
pub fn colour_u8(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0) as u8
}

/// Vertex colours (or rgb) against the golden ones, after the mesh's vertices were matched to the golden
/// mesh: the largest difference of the clamped values must stay within `bound` (colours live in [0, 1], so
/// the bound is absolute and relative at once); the bytes must equal the golden `*_vertex_colors_u8`
/// exactly, except by 1 where the golden `rgb * 255` lies within `255 * bound` of an integer (a rounding
/// edge: two values `bound` apart can truncate to neighbouring bytes there, nowhere else). Also checks the
/// golden bytes follow the stated convention. Returns (max difference, number of bytes off by one).
pub fn check_vertex_colours(
    name: &str,
    ours: &[[f32; 3]],
    golden_rgb: &[[f32; 3]],
    golden_u8: &[u8],
    bound: f32,
) -> (f32, usize) {
    assert_eq!(ours.len(), golden_rgb.len(), "{name}: colour count");
    assert_eq!(golden_u8.len(), 3 * golden_rgb.len(), "{name}: byte count");
    let mut max_diff = 0f32;
    let mut off_by_one = 0usize;
    let mut worst_edge = 0f32;
    for (v, (a, g)) in ours.iter().zip(golden_rgb).enumerate() {
        for c in 0..3 {
            assert!(
                a[c].is_finite(),
                "{name}: vertex {v} colour {c} is {}",
                a[c]
            );
            let (ac, gc) = (a[c].clamp(0.0, 1.0), g[c].clamp(0.0, 1.0));
            max_diff = max_diff.max((ac - gc).abs());
            let gb = golden_u8[3 * v + c];
            assert_eq!(
                colour_u8(g[c]),
                gb,
                "{name}: golden vertex {v} byte {c} does not follow (clamp(rgb,0,1)*255) as u8 (rgb {})",
                g[c]
            );
            let ab = colour_u8(a[c]);
            if ab != gb {
                let x = gc * 255.0;
                let edge = (x - x.round()).abs();
                assert!(
                    ab.abs_diff(gb) == 1 && edge <= 255.0 * bound,
                    "{name}: vertex {v} colour {c}: byte {ab}, golden {gb} (golden rgb*255 = {x}, {edge:.2e} from \
                     the nearest integer; only within 255 x {bound:e} may the bytes differ, by 1)"
                );
                off_by_one += 1;
                worst_edge = worst_edge.max(edge);
            }
        }
    }
    println!(
        "{name}: {} vertices, max |colour - golden| {max_diff:.3e} (bound {bound:.1e}); {off_by_one} of {} bytes off \
         by one (at most {worst_edge:.2e} from a rounding edge)",
        ours.len(),
        golden_u8.len()
    );
    assert!(
        max_diff <= bound,
        "{name}: colour error {max_diff:e} over {bound:e}"
    );
    (max_diff, off_by_one)
}
