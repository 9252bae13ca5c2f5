//! Order-independent mesh comparison against golden meshes.

use super::Golden;

/// Largest allowed distance between a vertex and its golden match.
pub const VERTEX_TOL: f32 = 1e-5;

/// How a mesh compares with a golden one.
#[derive(Debug)]
pub struct Comparison {
    pub n_vertices: (usize, usize),
    pub n_faces: (usize, usize),
    pub max_vertex_err: f32,
    pub faces_equal: bool,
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

pub fn assert_matches(name: &str, c: &Comparison) {
    println!("{name}: {c:?}");
    assert_eq!(c.n_vertices.0, c.n_vertices.1, "{name}: vertex count");
    assert_eq!(c.n_faces.0, c.n_faces.1, "{name}: face count");
    assert!(
        c.max_vertex_err <= VERTEX_TOL,
        "{name}: max vertex error {}",
        c.max_vertex_err
    );
    assert!(c.faces_equal, "{name}: face sets differ");
}
