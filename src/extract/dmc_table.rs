//! The dual-marching-cubes table of FlexiCubes, derived by code from a connectivity rule.
//!
//! For each of the 256 corner-sign configurations (bit k set = corner k inside, inside = sdf < 0; corner k
//! has offsets `(k&1, k>>1&1, k>>2&1)`), the table lists the cube's dual vertices, each as the set of crossed
//! cube edges whose crossing points it averages. Edges are numbered as FlexiCubes' `cube_edges`
//! ([`CUBE_EDGES`]).
//!
//! # The rule
//! A crossed edge belongs to the surface patch that separates the connected component of its inside end
//! from the connected component of its outside end; one dual vertex per patch. Corners are connected along
//! cube edges of equal sign, never through the cube interior. On an ambiguous face (two diagonal corners
//! inside, the other two outside) exactly one diagonal pair is connected across the face:
//! [`AmbiguityRule::InsideSeparated`] (the reference) joins the two outside corners and keeps the inside
//! corners apart. Because this depends only on the face's signs, two cubes sharing a face always agree.
//!
//! On top of that, the reference handles the FlexiCubes paper's C16/C19 cases: a configuration with exactly
//! one ambiguous face whose four crossed edges all fall into ONE dual vertex (the patch is a half-tube that
//! meets the face in two separate curves). These are the 36 configurations with 5 or 6 inside corners of
//! marching-cubes cases 3 and 6 (complemented). If the cube across that face is also such a configuration,
//! both would share one dual-vertex pair over four quads (a non-manifold edge), so the cube uses the grouping
//! of the complementary configuration `255 - c` instead (same crossed edges, the face resolved the other
//! way: two dual vertices). See [`DmcTable::problem_face`] and [`DmcTable::inverted`].
//!
//! # How it was established
//! Against `golden/slrm_tiny` (levels 0-4): the plain [`AmbiguityRule::InsideSeparated`] rule reproduced
//! levels 0, 3 and 4 exactly but missed 4 and 2 vertices at levels 1 and 2; the golden vertices there are
//! the joined grouping in pairs of face-adjacent cubes with configurations 215/203 and 199/203 (each with a
//! single ambiguous face, the shared one). With the inversion rule every level's vertices match.
//! [`AmbiguityRule::InsideJoined`] misses 15-37 vertices per level.

use std::sync::OnceLock;

/// Cube edges as FlexiCubes lists them: `(first corner, second corner)`. Y-edges are listed `(y+1, y)`,
/// which fixes the orientation of the quad built on each edge.
pub const CUBE_EDGES: [[usize; 2]; 12] = [
    [0, 1],
    [1, 5],
    [4, 5],
    [0, 4],
    [2, 3],
    [3, 7],
    [6, 7],
    [2, 6],
    [2, 0],
    [3, 1],
    [7, 5],
    [6, 4],
];

/// Marker for "edge not crossed" in [`DualConfig::edge_vertex`] and in the packed table.
pub const NO_VERTEX: u8 = 0xF;

/// How an ambiguous face connects its corners (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AmbiguityRule {
    /// The two outside corners are connected across the face, the inside ones are not (the reference).
    InsideSeparated,
    /// The two inside corners are connected across the face, the outside ones are not.
    InsideJoined,
}

/// The dual vertices of one configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DualConfig {
    /// Number of dual vertices (0 for the empty and the full cube, at most 4).
    pub n_vertices: u8,
    /// Per cube edge: the local dual vertex it belongs to, or [`NO_VERTEX`] if the edge is not crossed.
    pub edge_vertex: [u8; 12],
}

impl DualConfig {
    /// The crossed edges that dual vertex `v` averages, in ascending edge order.
    pub fn vertex_edges(&self, v: u8) -> impl Iterator<Item = usize> + '_ {
        (0..12).filter(move |&e| self.edge_vertex[e] == v)
    }
}

/// A face of the unit cube: `axis` (0 x, 1 y, 2 z) and `side` (0 at the low end, 1 at the high end).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CubeFace {
    /// Axis the face is perpendicular to.
    pub axis: u8,
    /// 0 = the face at offset 0 on `axis`, 1 = the face at offset 1.
    pub side: u8,
}

impl CubeFace {
    /// The face's four corners in cyclic order (diagonal pairs are `[0],[2]` and `[1],[3]`).
    pub fn ring(self) -> [usize; 4] {
        let a = self.axis as usize;
        let (u, v) = match a {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let base = (self.side as usize) << a;
        [base, base | 1 << u, base | 1 << u | 1 << v, base | 1 << v]
    }

    /// Offset (in cubes) of the neighbour across this face.
    pub fn neighbour_offset(self) -> [i64; 3] {
        let mut o = [0i64; 3];
        o[self.axis as usize] = if self.side == 1 { 1 } else { -1 };
        o
    }

    /// All six faces.
    pub fn all() -> [CubeFace; 6] {
        let mut out = [CubeFace { axis: 0, side: 0 }; 6];
        for (i, f) in out.iter_mut().enumerate() {
            *f = CubeFace {
                axis: (i / 2) as u8,
                side: (i % 2) as u8,
            };
        }
        out
    }
}

/// Whether `face` is ambiguous in configuration `config` (one diagonal pair inside, the other outside).
pub fn is_ambiguous(config: u8, face: CubeFace) -> bool {
    let r = face.ring();
    let s = |k: usize| (config >> k) & 1;
    s(r[0]) == s(r[2]) && s(r[1]) == s(r[3]) && s(r[0]) != s(r[1])
}

/// Derives the dual vertices of `config` under `rule`.
pub fn derive_config(config: u8, rule: AmbiguityRule) -> DualConfig {
    let inside = |k: usize| (config >> k) & 1 == 1;
    // Union-find over the 8 corners; tiny, so no ranks.
    let mut parent: [usize; 8] = std::array::from_fn(|k| k);
    fn find(p: &mut [usize; 8], mut x: usize) -> usize {
        while p[x] != x {
            x = p[x];
        }
        x
    }
    let union = |p: &mut [usize; 8], a: usize, b: usize| {
        let (ra, rb) = (find(p, a), find(p, b));
        p[ra] = rb;
    };
    for [a, b] in CUBE_EDGES {
        if inside(a) == inside(b) {
            union(&mut parent, a, b);
        }
    }
    for face in CubeFace::all() {
        if !is_ambiguous(config, face) {
            continue;
        }
        let r = face.ring();
        let (in_pair, out_pair) = if inside(r[0]) {
            ((r[0], r[2]), (r[1], r[3]))
        } else {
            ((r[1], r[3]), (r[0], r[2]))
        };
        let joined = match rule {
            AmbiguityRule::InsideSeparated => out_pair,
            AmbiguityRule::InsideJoined => in_pair,
        };
        union(&mut parent, joined.0, joined.1);
    }
    // A patch is named by (component of the inside end, component of the outside end), each component by
    // its lowest corner. Dual vertices are numbered in ascending (inside, outside) name: that is the order
    // the reference emits them in (checked on every two-vertex cube of the golden meshes).
    let mut lowest = [usize::MAX; 8];
    for k in 0..8 {
        let r = find(&mut parent, k);
        lowest[r] = lowest[r].min(k);
    }
    let mut patch_of_edge = [None; 12];
    let mut patches: Vec<(usize, usize)> = Vec::new();
    for (e, &[a, b]) in CUBE_EDGES.iter().enumerate() {
        if inside(a) == inside(b) {
            continue;
        }
        let (i, o) = if inside(a) { (a, b) } else { (b, a) };
        let key = (lowest[find(&mut parent, i)], lowest[find(&mut parent, o)]);
        patch_of_edge[e] = Some(key);
        if !patches.contains(&key) {
            patches.push(key);
        }
    }
    patches.sort_unstable();
    let mut edge_vertex = [NO_VERTEX; 12];
    for (ev, key) in edge_vertex.iter_mut().zip(patch_of_edge) {
        if let Some(key) = key {
            // Every key was pushed above, so the search always succeeds.
            *ev = patches.iter().position(|&p| p == key).unwrap_or(0) as u8;
        }
    }
    DualConfig {
        n_vertices: patches.len() as u8,
        edge_vertex,
    }
}

/// The full table: dual vertices of every configuration plus the C16/C19 problem faces.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DmcTable {
    configs: Vec<DualConfig>,
    problem: Vec<Option<CubeFace>>,
}

impl DmcTable {
    /// Derives the table under `rule`.
    pub fn derive(rule: AmbiguityRule) -> Self {
        let configs: Vec<DualConfig> = (0..=255u8).map(|c| derive_config(c, rule)).collect();
        let problem = (0..=255u8)
            .map(|c| {
                let amb: Vec<CubeFace> = CubeFace::all()
                    .into_iter()
                    .filter(|&f| is_ambiguous(c, f))
                    .collect();
                let [face] = amb[..] else { return None };
                let dc = &configs[c as usize];
                let r = face.ring();
                // The face's four crossed edges are the cube edges with both ends on the face.
                let mut vs = CUBE_EDGES
                    .iter()
                    .enumerate()
                    .filter(|(_, [a, b])| r.contains(a) && r.contains(b))
                    .map(|(e, _)| dc.edge_vertex[e]);
                let first = vs.next()?;
                vs.all(|v| v == first).then_some(face)
            })
            .collect();
        DmcTable { configs, problem }
    }

    /// The table the reference FlexiCubes uses ([`AmbiguityRule::InsideSeparated`]), built once.
    pub fn reference() -> &'static DmcTable {
        static T: OnceLock<DmcTable> = OnceLock::new();
        T.get_or_init(|| DmcTable::derive(AmbiguityRule::InsideSeparated))
    }

    /// Dual vertices of `config`.
    pub fn config(&self, config: u8) -> &DualConfig {
        &self.configs[config as usize]
    }

    /// For a C16/C19 configuration, the ambiguous face whose neighbour decides whether it is inverted.
    pub fn problem_face(&self, config: u8) -> Option<CubeFace> {
        self.problem[config as usize]
    }

    /// The configuration whose grouping an inverted cube uses: the complement (same crossed edges).
    pub fn inverted(config: u8) -> u8 {
        255 - config
    }

    /// Compact form for a GPU: two `u32` per configuration.
    /// Word 0: edges 0-7, 4 bits each (edge e in bits `4e..4e+4`), the local dual vertex or `0xF`.
    /// Word 1: edges 8-11 in bits 0-15, `n_vertices` in bits 16-19, and in bits 20-23 the problem face
    /// as `1 + 2*axis + side` (0 = not a C16/C19 configuration).
    pub fn packed(&self) -> Vec<u32> {
        let mut out = Vec::with_capacity(512);
        for c in 0..=255u8 {
            let dc = self.config(c);
            let mut w0 = 0u32;
            let mut w1 = 0u32;
            for (e, &v) in dc.edge_vertex.iter().enumerate() {
                if e < 8 {
                    w0 |= (v as u32) << (4 * e);
                } else {
                    w1 |= (v as u32) << (4 * (e - 8));
                }
            }
            w1 |= (dc.n_vertices as u32) << 16;
            if let Some(f) = self.problem_face(c) {
                w1 |= (1 + 2 * f.axis as u32 + f.side as u32) << 20;
            }
            out.push(w0);
            out.push(w1);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_edge_tables_are_the_cube_edges() {
        use crate::kernels::cpu::flexicubes::{EDGE_A, EDGE_B};
        for e in 0..12 {
            assert_eq!(
                [EDGE_A[e] as usize, EDGE_B[e] as usize],
                CUBE_EDGES[e],
                "edge {e}"
            );
        }
    }

    #[test]
    fn every_crossed_edge_has_exactly_one_vertex() {
        for rule in [AmbiguityRule::InsideSeparated, AmbiguityRule::InsideJoined] {
            let t = DmcTable::derive(rule);
            for c in 0..=255u8 {
                let dc = t.config(c);
                for (e, &[a, b]) in CUBE_EDGES.iter().enumerate() {
                    let crossed = ((c >> a) & 1) != ((c >> b) & 1);
                    assert_eq!(
                        crossed,
                        dc.edge_vertex[e] != NO_VERTEX,
                        "config {c} edge {e}"
                    );
                    if crossed {
                        assert!(dc.edge_vertex[e] < dc.n_vertices);
                    }
                }
                for v in 0..dc.n_vertices {
                    assert!(dc.vertex_edges(v).count() >= 3, "config {c} vertex {v}");
                }
            }
        }
    }

    #[test]
    fn complement_swaps_the_ambiguity_rule() {
        // Swapping inside and outside turns "inside separated" into "inside joined" with the same groups.
        let s = DmcTable::derive(AmbiguityRule::InsideSeparated);
        let j = DmcTable::derive(AmbiguityRule::InsideJoined);
        for c in 0..=255u8 {
            assert_eq!(s.config(c), j.config(255 - c), "config {c}");
        }
    }

    #[test]
    fn unambiguous_configs_agree_with_their_complement() {
        let t = DmcTable::reference();
        for c in 0..=255u8 {
            if CubeFace::all().iter().all(|&f| !is_ambiguous(c, f)) {
                assert_eq!(t.config(c), t.config(255 - c), "config {c}");
            }
        }
    }

    #[test]
    fn problem_configs_are_the_36_c16_c19_cases() {
        let t = DmcTable::reference();
        let probs: Vec<u8> = (0..=255u8)
            .filter(|&c| t.problem_face(c).is_some())
            .collect();
        assert_eq!(probs.len(), 36);
        for &c in &probs {
            let n_in = c.count_ones();
            assert!(n_in == 5 || n_in == 6, "config {c}");
            assert_eq!(t.config(c).n_vertices, 1);
            assert_eq!(t.config(DmcTable::inverted(c)).n_vertices, 2);
        }
        assert!(t.problem_face(61).is_some());
    }

    #[test]
    fn packed_round_trips() {
        let t = DmcTable::reference();
        let p = t.packed();
        assert_eq!(p.len(), 512);
        for c in 0..=255u8 {
            let (w0, w1) = (p[2 * c as usize], p[2 * c as usize + 1]);
            let dc = t.config(c);
            for e in 0..12 {
                let v = if e < 8 {
                    w0 >> (4 * e)
                } else {
                    w1 >> (4 * (e - 8))
                } & 0xF;
                assert_eq!(v as u8, dc.edge_vertex[e]);
            }
            assert_eq!(((w1 >> 16) & 0xF) as u8, dc.n_vertices);
            let pf = (w1 >> 20) & 0xF;
            assert_eq!(pf != 0, t.problem_face(c).is_some());
        }
    }
}
