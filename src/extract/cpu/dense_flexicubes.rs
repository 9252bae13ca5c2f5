//! FlexiCubes extraction (inference mode) on the CPU: the reference the GPU port is checked against.
//!
//! Steps, as the reference runs them:
//! 1. A surface cube has corners of both signs (inside = sdf < 0). Its configuration picks a row of the
//!    [`DmcTable`]; a C16/C19 configuration whose neighbour across the ambiguous face is one too uses the
//!    complement's grouping instead.
//! 2. Weights per cube: `beta = tanh(w[0..12])*0.5+1` per edge, `alpha = tanh(w[12..20])*0.5+1` per corner,
//!    `gamma = sigmoid(w[20])*0.5+0.25`.
//! 3. Crossing point on edge (a, b): `(x_a*(s_b*alpha_b) - x_b*(s_a*alpha_a)) / (s_b*alpha_b - s_a*alpha_a)`
//!    with this cube's alphas; a dual vertex is the beta-weighted mean of its edges' crossing points.
//! 4. One quad per sign-changing lattice edge shared by four surface cubes, its four dual vertices in
//!    ascending cube order, reordered `[0,1,3,2]` if the edge's first endpoint (as [`CUBE_EDGES`] lists it)
//!    is outside, else `[2,3,1,0]`; split `(0,1,2),(0,2,3)` if `gamma0*gamma2 > gamma1*gamma3`, else
//!    `(0,1,3),(3,1,2)`.
//!
//! Output order follows the reference: vertices grouped by their cube's dual-vertex count (ascending), then by
//! cube index, then table order; quads by their edge's `(v_a, v_b)` key, the outward-first ones before the
//! others.
//!
//! The lattice is reached through [`Lattice`] so a sparse (coarse-to-fine) lattice reuses this code.

use crate::extract::dmc_table::{DmcTable, CUBE_EDGES, NO_VERTEX};
use crate::field::GridSpec;
use crate::field::N_CUBE_WEIGHTS;
use crate::{Error, Result};

/// What the extraction needs to know about the lattice.
pub trait Lattice {
    /// The grid (index order, resolution).
    fn grid(&self) -> &GridSpec;
    /// Level sdf at vertex `v` (linear index). A sparse lattice returns a positive value for vertices it did
    /// not evaluate (they count as outside); it must be finite.
    fn sdf(&self, v: u64) -> f32;
    /// Deformed position of vertex `v` (FlexiCubes `x_nx3`).
    fn position(&self, v: u64) -> [f32; 3];
    /// Raw (pre-tanh/sigmoid) weights of cube `c`; zeros give plain dual marching cubes.
    fn raw_weights(&self, c: u64) -> [f32; N_CUBE_WEIGHTS];
    /// Cubes that may be surface cubes, ascending; every surface cube must be in it (a dense lattice lists
    /// all cubes).
    fn candidate_cubes(&self) -> Vec<u64>;
}

/// A dense lattice: one sdf and position per vertex, optional weights per cube.
#[derive(Debug, Clone, Copy)]
pub struct DenseLattice<'a> {
    grid: GridSpec,
    positions: &'a [[f32; 3]],
    sdf: &'a [f32],
    weights: Option<&'a [[f32; N_CUBE_WEIGHTS]]>,
}

impl<'a> DenseLattice<'a> {
    /// Checks the lengths against `grid` and that every sdf value is finite.
    pub fn new(
        grid: GridSpec,
        positions: &'a [[f32; 3]],
        sdf: &'a [f32],
        weights: Option<&'a [[f32; N_CUBE_WEIGHTS]]>,
    ) -> Result<Self> {
        grid.validate()?;
        let (nv, nc) = (grid.n_vertices(), grid.n_cubes());
        if positions.len() as u64 != nv || sdf.len() as u64 != nv {
            return Err(Error::invalid(format!(
                "flexicubes: grid {:?} has {nv} vertices but got {} positions and {} sdf values",
                grid.res,
                positions.len(),
                sdf.len()
            )));
        }
        if let Some(w) = weights {
            if w.len() as u64 != nc {
                return Err(Error::invalid(format!(
                    "flexicubes: grid {:?} has {nc} cubes but got {} weight rows",
                    grid.res,
                    w.len()
                )));
            }
        }
        if let Some(v) = sdf.iter().position(|s| !s.is_finite()) {
            return Err(Error::invalid(format!(
                "flexicubes: sdf[{v}] = {} is not finite",
                sdf[v]
            )));
        }
        Ok(DenseLattice {
            grid,
            positions,
            sdf,
            weights,
        })
    }
}

impl Lattice for DenseLattice<'_> {
    fn grid(&self) -> &GridSpec {
        &self.grid
    }
    fn sdf(&self, v: u64) -> f32 {
        self.sdf[v as usize]
    }
    fn position(&self, v: u64) -> [f32; 3] {
        self.positions[v as usize]
    }
    fn raw_weights(&self, c: u64) -> [f32; N_CUBE_WEIGHTS] {
        self.weights
            .map_or([0.0; N_CUBE_WEIGHTS], |w| w[c as usize])
    }
    fn candidate_cubes(&self) -> Vec<u64> {
        (0..self.grid.n_cubes()).collect()
    }
}

/// How gamma is computed from its raw weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GammaRule {
    /// `sigmoid(w)*0.5 + 0.25` (weight_scale 0.5, the reference).
    Half,
    /// `sigmoid(w)*0.25 + 0.25`, an alternative reading. The golden meshes do not tell the two apart (no
    /// quad's split changes there); [`GammaRule::Half`] is what weight_scale 0.5 gives in the reference.
    Quarter,
}

/// The extracted mesh in the model frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FlexiMesh {
    /// Every dual vertex of every surface cube, also those no face uses.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles (model-frame winding: counter-clockwise seen from outside).
    pub faces: Vec<[u32; 3]>,
    /// Linear index of the cube each vertex belongs to.
    pub vertex_cube: Vec<u64>,
}

/// Normalised FlexiCubes weights of one cube.
#[derive(Debug, Clone, Copy)]
struct CubeWeights {
    beta: [f32; 12],
    alpha: [f32; 8],
    gamma: f32,
}

fn normalise(w: &[f32; N_CUBE_WEIGHTS], rule: GammaRule) -> CubeWeights {
    let sig = 1.0 / (1.0 + (-w[20]).exp());
    CubeWeights {
        beta: std::array::from_fn(|e| w[e].tanh() * 0.5 + 1.0),
        alpha: std::array::from_fn(|k| w[12 + k].tanh() * 0.5 + 1.0),
        gamma: match rule {
            GammaRule::Half => sig * 0.5 + 0.25,
            GammaRule::Quarter => sig * 0.25 + 0.25,
        },
    }
}

/// Linear vertex indices of the 8 corners of cube `c`.
fn cube_corners(grid: &GridSpec, c: u64) -> [u64; 8] {
    let cc = grid.cube_coord(c);
    std::array::from_fn(|k| grid.vertex_index(GridSpec::cube_corner(cc, k)))
}

/// Sign configuration of cube `c` (bit k = corner k inside).
fn config_of<L: Lattice + ?Sized>(lat: &L, c: u64) -> u8 {
    let corners = cube_corners(lat.grid(), c);
    let mut cfg = 0u8;
    for (k, &v) in corners.iter().enumerate() {
        if lat.sdf(v) < 0.0 {
            cfg |= 1 << k;
        }
    }
    cfg
}

/// The cube across `offset` from `c`, if it is inside the grid.
fn neighbour(grid: &GridSpec, c: u64, offset: [i64; 3]) -> Option<u64> {
    let cc = grid.cube_coord(c);
    let mut n = [0u32; 3];
    for a in 0..3 {
        let v = cc[a] as i64 + offset[a];
        if v < 0 || v >= grid.res[a] as i64 {
            return None;
        }
        n[a] = v as u32;
    }
    Some(grid.cube_index(n))
}

/// The table row a surface cube uses: its own configuration, or the complement for an inverted C16/C19 cube.
fn table_case<L: Lattice + ?Sized>(lat: &L, table: &DmcTable, c: u64, cfg: u8) -> u8 {
    let Some(face) = table.problem_face(cfg) else {
        return cfg;
    };
    match neighbour(lat.grid(), c, face.neighbour_offset()) {
        // The neighbour's own (uninverted) configuration decides, as in the reference.
        Some(n) if table.problem_face(config_of(lat, n)).is_some() => DmcTable::inverted(cfg),
        _ => cfg,
    }
}

/// One surface cube after step 1.
struct SurfaceCube {
    cube: u64,
    corners: [u64; 8],
    case: u8,
    weights: CubeWeights,
}

/// Runs FlexiCubes on `lat` with the reference table and gamma rule.
pub fn extract<L: Lattice + ?Sized>(lat: &L) -> FlexiMesh {
    extract_with(lat, DmcTable::reference(), GammaRule::Half)
}

/// Runs FlexiCubes on a dense lattice (see [`DenseLattice::new`] for the checks).
pub fn extract_dense(
    grid: GridSpec,
    positions: &[[f32; 3]],
    sdf: &[f32],
    weights: Option<&[[f32; N_CUBE_WEIGHTS]]>,
) -> Result<FlexiMesh> {
    Ok(extract(&DenseLattice::new(grid, positions, sdf, weights)?))
}

/// Runs FlexiCubes on `lat` with an explicit table and gamma rule.
pub fn extract_with<L: Lattice + ?Sized>(lat: &L, table: &DmcTable, gamma: GammaRule) -> FlexiMesh {
    let grid = *lat.grid();
    // Step 1: surface cubes in ascending cube order.
    let mut surf: Vec<SurfaceCube> = Vec::new();
    for c in lat.candidate_cubes() {
        let cfg = config_of(lat, c);
        if cfg == 0 || cfg == 255 {
            continue;
        }
        surf.push(SurfaceCube {
            cube: c,
            corners: cube_corners(&grid, c),
            case: table_case(lat, table, c, cfg),
            weights: normalise(&lat.raw_weights(c), gamma),
        });
    }

    // Vertex order of the reference: by dual-vertex count, then cube (stable sort keeps cube order).
    let mut order: Vec<usize> = (0..surf.len()).collect();
    order.sort_by_key(|&i| table.config(surf[i].case).n_vertices);
    let mut first_vertex = vec![0u32; surf.len()];
    let mut mesh = FlexiMesh::default();
    for &i in &order {
        let sc = &surf[i];
        first_vertex[i] = mesh.vertices.len() as u32;
        let dc = table.config(sc.case);
        for v in 0..dc.n_vertices {
            let mut num = [0f32; 3];
            let mut den = 0f32;
            for e in dc.vertex_edges(v) {
                let p = crossing(lat, sc, e);
                let b = sc.weights.beta[e];
                for a in 0..3 {
                    num[a] += b * p[a];
                }
                den += b;
            }
            mesh.vertices
                .push([num[0] / den, num[1] / den, num[2] / den]);
            mesh.vertex_cube.push(sc.cube);
        }
    }

    // Step 4: every (lattice edge, cube, dual vertex) of a crossed edge, grouped by the edge's key.
    let mut uses: Vec<(u64, u64, usize, u32)> = Vec::new();
    for (i, sc) in surf.iter().enumerate() {
        let dc = table.config(sc.case);
        for (e, &[a, b]) in CUBE_EDGES.iter().enumerate() {
            let v = dc.edge_vertex[e];
            if v != NO_VERTEX {
                uses.push((sc.corners[a], sc.corners[b], i, first_vertex[i] + v as u32));
            }
        }
    }
    // Surface cubes are in ascending cube order, so sorting by (edge, surface index) gives ascending cubes.
    uses.sort_unstable_by_key(|u| (u.0, u.1, u.2));
    let mut outward = Vec::new();
    let mut inward = Vec::new();
    for group in uses.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)) {
        // Boundary edges touch fewer than four cubes and make no face.
        let [q0, q1, q2, q3] = group else { continue };
        let q = [q0, q1, q2, q3];
        let quad = if lat.sdf(q0.0) > 0.0 {
            [q[0], q[1], q[3], q[2]]
        } else {
            [q[2], q[3], q[1], q[0]]
        };
        let g = quad.map(|u| surf[u.2].weights.gamma);
        let v = quad.map(|u| u.3);
        let tris = if g[0] * g[2] > g[1] * g[3] {
            [[v[0], v[1], v[2]], [v[0], v[2], v[3]]]
        } else {
            [[v[0], v[1], v[3]], [v[3], v[1], v[2]]]
        };
        if lat.sdf(q0.0) > 0.0 {
            outward.extend(tris);
        } else {
            inward.extend(tris);
        }
    }
    mesh.faces = outward;
    mesh.faces.extend(inward);
    mesh
}

/// Crossing point of cube edge `e` of `sc`, interpolated with this cube's alphas.
fn crossing<L: Lattice + ?Sized>(lat: &L, sc: &SurfaceCube, e: usize) -> [f32; 3] {
    let [a, b] = CUBE_EDGES[e];
    let (va, vb) = (sc.corners[a], sc.corners[b]);
    let wa = lat.sdf(va) * sc.weights.alpha[a];
    let wb = lat.sdf(vb) * sc.weights.alpha[b];
    let (xa, xb) = (lat.position(va), lat.position(vb));
    let den = wb - wa;
    std::array::from_fn(|k| (xa[k] * wb - xb[k] * wa) / den)
}
