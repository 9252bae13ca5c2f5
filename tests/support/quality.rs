//! Mesh quality measures for tests and benchmarks: topology checks, the generalised winding number,
//! area-weighted surface sampling, and Chamfer distance / F1 score between point sets.
//!
//! Metrics are computed in f64 so that they measure the mesh, not the metric's rounding.

use std::collections::HashMap;

use stdgen::field::reference::SplitMix64;

/// Topology of a triangle index list, as [`closed_and_manifold`] finds it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ManifoldReport {
    /// Number of triangles (`indices.len() / 3`).
    pub n_triangles: usize,
    /// Number of distinct undirected edges of the non-degenerate triangles.
    pub n_edges: usize,
    /// Triangles with a repeated vertex index.
    pub degenerate_triangles: usize,
    /// Edges used by exactly one triangle (holes).
    pub boundary_edges: usize,
    /// Edges used by three or more triangles.
    pub non_manifold_edges: usize,
    /// Edges used by two triangles in the same direction (inconsistent orientation).
    pub misoriented_edges: usize,
    /// Vertices whose incident triangles form more than one fan (e.g. two cones touching at a tip).
    pub non_manifold_vertices: usize,
    /// Whether `indices.len()` was not a multiple of 3 (the tail is ignored).
    pub ragged: bool,
}

impl ManifoldReport {
    /// Closed, consistently oriented two-manifold without degenerate triangles.
    pub fn is_closed_manifold(&self) -> bool {
        !self.ragged
            && self.degenerate_triangles == 0
            && self.boundary_edges == 0
            && self.non_manifold_edges == 0
            && self.misoriented_edges == 0
            && self.non_manifold_vertices == 0
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let up = parent[parent[x as usize] as usize];
        parent[x as usize] = up;
        x = up;
    }
    x
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra as usize] = rb;
    }
}

/// Checks that every undirected edge is used by exactly two triangles in opposite directions, that no
/// triangle repeats a vertex, and that each vertex's triangles form one fan.
pub fn closed_and_manifold(indices: &[u32]) -> ManifoldReport {
    let n_tri = indices.len() / 3;
    let mut r = ManifoldReport {
        n_triangles: n_tri,
        ragged: indices.len() % 3 != 0,
        ..Default::default()
    };
    // Undirected edge -> (triangle, corner of its first vertex, forward?) uses.
    let mut edges: HashMap<(u32, u32), Vec<(u32, bool)>> = HashMap::with_capacity(n_tri * 3 / 2);
    for t in 0..n_tri {
        let tri = &indices[3 * t..3 * t + 3];
        if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
            r.degenerate_triangles += 1;
            continue;
        }
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            edges
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push((t as u32, a < b));
        }
    }
    r.n_edges = edges.len();
    // Corners (3*t + k) joined across manifold edges; a vertex with corners in two classes is pinched.
    let mut parent: Vec<u32> = (0..3 * n_tri as u32).collect();
    let corner = |t: u32, v: u32| -> u32 {
        let base = 3 * t as usize;
        let k = (0..3).find(|&k| indices[base + k] == v).unwrap_or(0);
        3 * t + k as u32
    };
    for (&(a, b), uses) in &edges {
        match uses.len() {
            1 => r.boundary_edges += 1,
            2 => {
                if uses[0].1 == uses[1].1 {
                    r.misoriented_edges += 1;
                }
                let (t0, t1) = (uses[0].0, uses[1].0);
                union(&mut parent, corner(t0, a), corner(t1, a));
                union(&mut parent, corner(t0, b), corner(t1, b));
            }
            _ => r.non_manifold_edges += 1,
        }
    }
    let mut fan_of: HashMap<u32, u32> = HashMap::new();
    let mut pinched: HashMap<u32, bool> = HashMap::new();
    for t in 0..n_tri {
        let tri = &indices[3 * t..3 * t + 3];
        if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
            continue;
        }
        for (k, &v) in tri.iter().enumerate() {
            let root = find(&mut parent, (3 * t + k) as u32);
            let first = *fan_of.entry(v).or_insert(root);
            if first != root {
                pinched.insert(v, true);
            }
        }
    }
    r.non_manifold_vertices = pinched.len();
    r
}

/// `a - q` in f64.
pub fn sub(a: [f32; 3], q: [f64; 3]) -> [f64; 3] {
    [a[0] as f64 - q[0], a[1] as f64 - q[1], a[2] as f64 - q[2]]
}

/// Dot product.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Generalised winding number of a triangle mesh at each query point: the sum of the triangles' signed
/// solid angles (van Oosterom–Strackee) over 4π. For a closed, outward (counter-clockwise) oriented mesh it
/// is 1 inside and 0 outside; triangles with an out-of-range index are skipped.
pub fn winding_numbers(positions: &[[f32; 3]], indices: &[u32], queries: &[[f32; 3]]) -> Vec<f64> {
    let n_vert = positions.len();
    let tris: Vec<[usize; 3]> = indices
        .chunks_exact(3)
        .map(|t| [t[0] as usize, t[1] as usize, t[2] as usize])
        .filter(|t| t.iter().all(|&i| i < n_vert))
        .collect();
    queries
        .iter()
        .map(|q| {
            let q = [q[0] as f64, q[1] as f64, q[2] as f64];
            let mut omega = 0.0f64;
            for t in &tris {
                let a = sub(positions[t[0]], q);
                let b = sub(positions[t[1]], q);
                let c = sub(positions[t[2]], q);
                let (la, lb, lc) = (norm(a), norm(b), norm(c));
                let num = dot(a, cross(b, c));
                let den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la;
                omega += 2.0 * num.atan2(den);
            }
            omega / (4.0 * std::f64::consts::PI)
        })
        .collect()
}

/// `n` points uniformly distributed by area on a triangle mesh (deterministic for `seed`). Returns no
/// points if the mesh has no area or an index is out of range.
pub fn sample_mesh_surface(
    positions: &[[f32; 3]],
    indices: &[u32],
    n: usize,
    seed: u64,
) -> Vec<[f32; 3]> {
    let n_vert = positions.len();
    if indices.iter().any(|&i| i as usize >= n_vert) {
        return Vec::new();
    }
    let tris: Vec<[usize; 3]> = indices
        .chunks_exact(3)
        .map(|t| [t[0] as usize, t[1] as usize, t[2] as usize])
        .collect();
    let mut cum = Vec::with_capacity(tris.len());
    let mut total = 0.0f64;
    for t in &tris {
        let o = positions[t[0]];
        let o64 = [o[0] as f64, o[1] as f64, o[2] as f64];
        let e1 = sub(positions[t[1]], o64);
        let e2 = sub(positions[t[2]], o64);
        total += 0.5 * norm(cross(e1, e2));
        cum.push(total);
    }
    if total <= 0.0 || !total.is_finite() {
        return Vec::new();
    }
    let mut rng = SplitMix64(seed);
    (0..n)
        .map(|_| {
            let x = rng.next_f64() * total;
            let i = cum.partition_point(|&c| c <= x).min(tris.len() - 1);
            let t = tris[i];
            // Uniform barycentrics: the square-root warp of two uniforms.
            let s = rng.next_f64().sqrt();
            let u = rng.next_f64();
            let (wa, wb, wc) = (1.0 - s, s * (1.0 - u), s * u);
            let (a, b, c) = (positions[t[0]], positions[t[1]], positions[t[2]]);
            let mut p = [0.0f32; 3];
            for k in 0..3 {
                p[k] = (wa * a[k] as f64 + wb * b[k] as f64 + wc * c[k] as f64) as f32;
            }
            p
        })
        .collect()
}

/// Points below this count per leaf are searched by brute force.
const LEAF: usize = 8;

/// A static k-d tree over 3D points for nearest-neighbour queries (median splits, cycling axes).
#[derive(Debug, Clone)]
pub struct KdTree {
    pts: Vec<[f32; 3]>,
}

impl KdTree {
    /// Builds the tree over a copy of `points`.
    pub fn new(points: &[[f32; 3]]) -> Self {
        let mut pts = points.to_vec();
        Self::build(&mut pts, 0);
        KdTree { pts }
    }

    fn build(pts: &mut [[f32; 3]], depth: usize) {
        if pts.len() <= LEAF {
            return;
        }
        let axis = depth % 3;
        let mid = pts.len() / 2;
        pts.select_nth_unstable_by(mid, |a, b| a[axis].total_cmp(&b[axis]));
        let (left, right) = pts.split_at_mut(mid);
        Self::build(left, depth + 1);
        Self::build(&mut right[1..], depth + 1);
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// Whether the tree has no points.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// Distance from `q` to the nearest point of the tree (infinity for an empty tree).
    pub fn nearest_distance(&self, q: [f32; 3]) -> f64 {
        let q = [q[0] as f64, q[1] as f64, q[2] as f64];
        let mut best = f64::INFINITY;
        Self::search(&self.pts, 0, q, &mut best);
        best.sqrt()
    }

    fn search(pts: &[[f32; 3]], depth: usize, q: [f64; 3], best: &mut f64) {
        if pts.len() <= LEAF {
            for p in pts {
                let d = dot(sub(*p, q), sub(*p, q));
                if d < *best {
                    *best = d;
                }
            }
            return;
        }
        let axis = depth % 3;
        let mid = pts.len() / 2;
        let p = pts[mid];
        let d = dot(sub(p, q), sub(p, q));
        if d < *best {
            *best = d;
        }
        let diff = q[axis] - p[axis] as f64;
        let (near, far) = if diff < 0.0 {
            (&pts[..mid], &pts[mid + 1..])
        } else {
            (&pts[mid + 1..], &pts[..mid])
        };
        Self::search(near, depth + 1, q, best);
        if diff * diff < *best {
            Self::search(far, depth + 1, q, best);
        }
    }
}

/// Chamfer distance and F1 score between a predicted and a ground-truth point set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointSetMetrics {
    /// Mean distance from each predicted point to its nearest ground-truth point.
    pub pred_to_gt: f64,
    /// Mean distance from each ground-truth point to its nearest predicted point.
    pub gt_to_pred: f64,
    /// Chamfer distance: the mean of the two directed means (unsquared distances).
    pub chamfer: f64,
    /// Fraction of predicted points within the threshold of a ground-truth point.
    pub precision: f64,
    /// Fraction of ground-truth points within the threshold of a predicted point.
    pub recall: f64,
    /// `2PR / (P + R)`, zero when both are zero.
    pub f1: f64,
}

/// Directed nearest-neighbour statistics: (mean distance, fraction within `threshold`).
fn directed(from: &[[f32; 3]], to: &KdTree, threshold: f64) -> (f64, f64) {
    if from.is_empty() {
        return (0.0, 0.0);
    }
    let mut sum = 0.0f64;
    let mut hits = 0usize;
    for p in from {
        let d = to.nearest_distance(*p);
        sum += d;
        if d <= threshold {
            hits += 1;
        }
    }
    (sum / from.len() as f64, hits as f64 / from.len() as f64)
}

/// Chamfer distance and F1 score at `threshold` between `pred` and `gt`. Against an empty set the
/// distances are infinite and the scores zero.
pub fn chamfer_f1(pred: &[[f32; 3]], gt: &[[f32; 3]], threshold: f64) -> PointSetMetrics {
    let gt_tree = KdTree::new(gt);
    let pred_tree = KdTree::new(pred);
    let (pred_to_gt, precision) = if gt.is_empty() {
        (f64::INFINITY, 0.0)
    } else {
        directed(pred, &gt_tree, threshold)
    };
    let (gt_to_pred, recall) = if pred.is_empty() {
        (f64::INFINITY, 0.0)
    } else {
        directed(gt, &pred_tree, threshold)
    };
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    PointSetMetrics {
        pred_to_gt,
        gt_to_pred,
        chamfer: 0.5 * (pred_to_gt + gt_to_pred),
        precision,
        recall,
        f1,
    }
}
