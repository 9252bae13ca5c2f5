//! CPU reference of `shaders/flexicubes.wgsl`: FlexiCubes (inference mode) on the sparse brick lattice as
//! the same chain of passes, each writing one array, compacted with [`super::scan::scan`] in between.
//! Helper and entry-point names are the WGSL's; globals the WGSL reads become the fields of [`Surface`]
//! and [`Quads`].

use super::lattice::{vec4, xyz, Lattice, NONE};
use glam::{IVec3, Vec3};

/// `EDGE_A`: FlexiCubes `cube_edges` first endpoints (corner k = (k&1, k>>1&1, k>>2&1)).
pub const EDGE_A: [u32; 12] = [0, 1, 4, 0, 2, 3, 6, 2, 2, 3, 7, 6];
/// `EDGE_B`: FlexiCubes `cube_edges` second endpoints.
pub const EDGE_B: [u32; 12] = [1, 5, 5, 4, 3, 7, 7, 6, 0, 1, 5, 4];

/// `corner_offset`.
pub fn corner_offset(k: u32) -> IVec3 {
    IVec3::new((k & 1) as i32, ((k >> 1) & 1) as i32, ((k >> 2) & 1) as i32)
}

/// `tanh_w`: the alpha/beta normalisation.
pub fn tanh_w(x: f32) -> f32 {
    x.tanh() * 0.5 + 1.0
}

/// The level sdf and the packed dual-vertex table on the lattice: what the case helpers read.
#[derive(Debug, Clone, Copy)]
pub struct Surface<'a> {
    /// The lattice and the dispatch's parameters.
    pub lat: Lattice<'a>,
    /// Level sdf per storage slot.
    pub lsdf: &'a [f32],
    /// `DmcTable::packed`, two words per configuration.
    pub dmc: &'a [u32],
}

impl Surface<'_> {
    /// `res`.
    pub fn res(&self) -> IVec3 {
        let p = &self.lat.params;
        IVec3::new(p.res_x as i32, p.res_y as i32, p.res_z as i32)
    }

    /// `valid_cube`.
    pub fn valid_cube(&self, c: IVec3) -> bool {
        c.cmpge(IVec3::ZERO).all() && c.cmplt(self.res()).all()
    }

    /// `sdf_at`: level sdf at a lattice vertex; vertices that were never evaluated are outside.
    pub fn sdf_at(&self, v: IVec3) -> f32 {
        let s = self.lat.vertex_slot(v);
        if s == NONE {
            return 1.0;
        }
        self.lsdf[s as usize]
    }

    /// `raw_case`: the cube's sign configuration (bit k: corner k inside).
    pub fn raw_case(&self, c: IVec3) -> u32 {
        let mut case_id = 0u32;
        for k in 0..8 {
            if self.sdf_at(c + corner_offset(k)) < 0.0 {
                case_id |= 1 << k;
            }
        }
        case_id
    }

    /// `num_vd`.
    pub fn num_vd(&self, case_id: u32) -> u32 {
        (self.dmc[(case_id * 2 + 1) as usize] >> 16) & 0xf
    }

    /// `edge_vd`: local dual vertex of edge `e` (0xf: not crossed).
    pub fn edge_vd(&self, case_id: u32, e: u32) -> u32 {
        if e < 8 {
            return (self.dmc[(case_id * 2) as usize] >> (4 * e)) & 0xf;
        }
        (self.dmc[(case_id * 2 + 1) as usize] >> (4 * (e - 8))) & 0xf
    }

    /// `problem_face`: 1 + 2*axis + side of a C16/C19 configuration's ambiguous face, 0 for none.
    pub fn problem_face(&self, case_id: u32) -> u32 {
        (self.dmc[(case_id * 2 + 1) as usize] >> 20) & 0xf
    }

    /// `final_case`: the configuration after the C16/C19 check against the neighbour across the problem
    /// face.
    pub fn final_case(&self, c: IVec3, case_id: u32) -> u32 {
        let pf = self.problem_face(case_id);
        if pf == 0 {
            return case_id;
        }
        let axis = ((pf - 1) / 2) as usize;
        let mut d = IVec3::ZERO;
        d[axis] = if ((pf - 1) & 1) == 1 { 1 } else { -1 };
        let n = c + d;
        if !self.valid_cube(n) || self.problem_face(self.raw_case(n)) == 0 {
            return case_id;
        }
        255 - case_id
    }

    /// `cube_slot`.
    pub fn cube_slot(&self, c: IVec3) -> u32 {
        if !self.valid_cube(c) {
            return NONE;
        }
        self.lat.vertex_slot(c)
    }

    /// `sign_change`.
    pub fn sign_change(&self, v0: IVec3, v1: IVec3) -> bool {
        (self.sdf_at(v0) < 0.0) != (self.sdf_at(v1) < 0.0)
    }

    /// `owns_quad`: whether the cube at `o` owns a quad on its axis-`axis` edge from corner 0: the edge
    /// changes sign and all four cubes around it exist.
    pub fn owns_quad(&self, o: IVec3, axis: u32) -> bool {
        if !self.valid_cube(o) {
            return false;
        }
        let mut step = IVec3::ZERO;
        step[axis as usize] = 1;
        if !self.sign_change(o, o + step) {
            return false;
        }
        let mut need = IVec3::ONE;
        need[axis as usize] = 0;
        o.cmpge(need).all()
    }
}

/// `edge_owner`: owner cube offset and axis of local edge `e` (the quad of a lattice edge belongs to the
/// cube whose corner 0 is the edge's lower endpoint).
pub fn edge_owner(e: u32) -> (IVec3, u32) {
    match e {
        0 => (IVec3::new(0, 0, 0), 0),
        2 => (IVec3::new(0, 0, 1), 0),
        4 => (IVec3::new(0, 1, 0), 0),
        6 => (IVec3::new(0, 1, 1), 0),
        8 => (IVec3::new(0, 0, 0), 1),
        9 => (IVec3::new(1, 0, 0), 1),
        10 => (IVec3::new(1, 0, 1), 1),
        11 => (IVec3::new(0, 0, 1), 1),
        3 => (IVec3::new(0, 0, 0), 2),
        1 => (IVec3::new(1, 0, 0), 2),
        5 => (IVec3::new(1, 1, 0), 2),
        _ => (IVec3::new(0, 1, 0), 2),
    }
}

/// What the quad passes read: the surface plus the compacted cubes and their dual vertices.
#[derive(Debug, Clone, Copy)]
pub struct Quads<'a> {
    /// Level sdf and table.
    pub surf: Surface<'a>,
    /// Surface cube -> cube slot.
    pub surf_cubes: &'a [u32],
    /// Cube slot -> surface cube, or [`NONE`].
    pub cube_surf: &'a [u32],
    /// Final configuration per surface cube.
    pub surf_case: &'a [u32],
    /// First dual vertex per surface cube (exclusive scan, total appended).
    pub vd_scan: &'a [u32],
    /// Dual vertex positions (xyz) and gamma (w).
    pub vd_pos: &'a [[f32; 4]],
}

impl Quads<'_> {
    /// `vd_of`: global dual vertex of local edge `e` of the cube at `c`.
    pub fn vd_of(&self, c: IVec3, e: u32) -> u32 {
        let k = self.cube_surf[self.surf.cube_slot(c) as usize] as usize;
        self.vd_scan[k] + self.surf.edge_vd(self.surf_case[k], e)
    }

    /// `build_quad`: the two triangles of the quad owned by cube `o` on `axis`: the four cubes around the
    /// edge in ascending cube index, reordered so faces point to positive sdf, split along the diagonal
    /// with the larger gamma product.
    pub fn build_quad(&self, o: IVec3, axis: u32) -> [u32; 6] {
        let (q, first) = if axis == 0 {
            (
                [
                    self.vd_of(o - IVec3::new(0, 1, 1), 6),
                    self.vd_of(o - IVec3::new(0, 1, 0), 4),
                    self.vd_of(o - IVec3::new(0, 0, 1), 2),
                    self.vd_of(o, 0),
                ],
                o,
            )
        } else if axis == 1 {
            (
                [
                    self.vd_of(o - IVec3::new(1, 0, 1), 10),
                    self.vd_of(o - IVec3::new(1, 0, 0), 9),
                    self.vd_of(o - IVec3::new(0, 0, 1), 11),
                    self.vd_of(o, 8),
                ],
                // y-edges are listed (y+1, y) in cube_edges: the first endpoint is the upper one.
                o + IVec3::new(0, 1, 0),
            )
        } else {
            (
                [
                    self.vd_of(o - IVec3::new(1, 1, 0), 5),
                    self.vd_of(o - IVec3::new(1, 0, 0), 1),
                    self.vd_of(o - IVec3::new(0, 1, 0), 7),
                    self.vd_of(o, 3),
                ],
                o,
            )
        };
        let r = if self.surf.sdf_at(first) > 0.0 {
            [q[0], q[1], q[3], q[2]]
        } else {
            [q[2], q[3], q[1], q[0]]
        };
        let w = |i: u32| self.vd_pos[i as usize][3];
        let g02 = w(r[0]) * w(r[2]);
        let g13 = w(r[1]) * w(r[3]);
        if g02 > g13 {
            return [r[0], r[1], r[2], r[0], r[2], r[3]];
        }
        [r[0], r[1], r[3], r[3], r[1], r[2]]
    }
}

/// `surface_cubes`: flag per cube slot `0..count`: the cube exists and has corners of both signs.
pub fn surface_cubes(surf: &Surface<'_>, surf_flags: &mut [u32]) {
    for t in 0..surf.lat.params.count {
        let c = surf.lat.slot_vertex(t);
        let mut flag = 0u32;
        if surf.valid_cube(c) {
            let case_id = surf.raw_case(c);
            flag = u32::from(case_id != 0 && case_id != 255);
        }
        surf_flags[t as usize] = flag;
    }
}

/// `compact_cubes`: surface cubes to a list (slot order), the slot -> surface map and the linear cube ids
/// the field's cube weights are asked for.
pub fn compact_cubes(
    lat: &Lattice<'_>,
    surf_flags: &[u32],
    surf_scan: &[u32],
    surf_cubes: &mut [u32],
    cube_surf: &mut [u32],
    surf_ids: &mut [u32],
) {
    let params = &lat.params;
    for t in 0..params.count {
        let ti = t as usize;
        if surf_flags[ti] != 0 {
            let k = surf_scan[ti] as usize;
            let c = lat.slot_vertex(t).as_uvec3();
            surf_cubes[k] = t;
            cube_surf[ti] = k as u32;
            surf_ids[k] = (c.x * params.res_y + c.y) * params.res_z + c.z;
        } else {
            cube_surf[ti] = NONE;
        }
    }
}

/// `count_vd`: final configuration and dual-vertex count of surface cubes `0..count`.
pub fn count_vd(surf: &Surface<'_>, surf_cubes: &[u32], surf_case: &mut [u32], counts: &mut [u32]) {
    for k in 0..surf.lat.params.count as usize {
        let c = surf.lat.slot_vertex(surf_cubes[k]);
        let fc = surf.final_case(c, surf.raw_case(c));
        surf_case[k] = fc;
        counts[k] = surf.num_vd(fc);
    }
}

/// `dual_vertices`: the dual vertices of surface cubes `base..base+count` (beta-weighted means of their
/// edges' alpha-weighted crossings, gamma in w) and the cube each belongs to. `weights` holds 21 raw weights
/// per surface cube (12 beta, 8 alpha, gamma). `vdef` is a window of the deformation starting at storage
/// index `aux0` (0: the whole array).
#[allow(clippy::too_many_arguments)] // One parameter per WGSL binding, as the kernel reads them.
pub fn dual_vertices(
    surf: &Surface<'_>,
    vdef: &[[f32; 4]],
    surf_cubes: &[u32],
    weights: &[f32],
    surf_case: &[u32],
    vd_scan: &[u32],
    vd_pos: &mut [[f32; 4]],
    vd_cube: &mut [u32],
) {
    let lat = &surf.lat;
    let window = lat.params.aux0 as usize;
    for k in lat.params.base..lat.params.base + lat.params.count {
        let ku = k as usize;
        let c = lat.slot_vertex(surf_cubes[ku]);
        let fc = surf_case[ku];
        let base = vd_scan[ku];
        let wb = ku * 21;
        let gamma = 1.0 / (1.0 + (-weights[wb + 20]).exp()) * 0.5 + 0.25;
        let mut x = [Vec3::ZERO; 8];
        let mut s = [0.0f32; 8];
        let mut alpha = [0.0f32; 8];
        for j in 0..8u32 {
            let ju = j as usize;
            let v = c + corner_offset(j);
            let slot = lat.vertex_slot(v);
            let mut d = Vec3::ZERO;
            let mut sd = 1.0;
            if slot != NONE {
                d = xyz(vdef[slot as usize - window]);
                sd = surf.lsdf[slot as usize];
            }
            x[ju] = lat.grid_position(v) + d;
            s[ju] = sd;
            alpha[ju] = tanh_w(weights[wb + 12 + ju]);
        }
        let n = surf.num_vd(fc);
        for i in 0..n {
            let mut acc = Vec3::ZERO;
            let mut bsum = 0.0f32;
            for e in 0..12u32 {
                if surf.edge_vd(fc, e) != i {
                    continue;
                }
                let a = EDGE_A[e as usize] as usize;
                let b = EDGE_B[e as usize] as usize;
                let wa = s[a] * alpha[a];
                let wbb = s[b] * alpha[b];
                let ue = (x[a] * wbb - x[b] * wa) / (wbb - wa);
                let beta = tanh_w(weights[wb + e as usize]);
                acc += ue * beta;
                bsum += beta;
            }
            vd_pos[(base + i) as usize] = vec4(acc / bsum, gamma);
            vd_cube[(base + i) as usize] = k;
        }
    }
}

/// `count_quads`: quads owned by surface cubes `0..count`.
pub fn count_quads(surf: &Surface<'_>, surf_cubes: &[u32], counts: &mut [u32]) {
    for k in 0..surf.lat.params.count as usize {
        let c = surf.lat.slot_vertex(surf_cubes[k]);
        let mut n = 0u32;
        for axis in 0..3 {
            if surf.owns_quad(c, axis) {
                n += 1;
            }
        }
        counts[k] = n;
    }
}

/// `emit_quads`: the triangles of surface cubes `0..count`, six indices per owned quad at `quad_scan`.
pub fn emit_quads(q: &Quads<'_>, quad_scan: &[u32], indices: &mut [u32]) {
    let surf = &q.surf;
    for k in 0..surf.lat.params.count as usize {
        let c = surf.lat.slot_vertex(q.surf_cubes[k]);
        let mut at = (quad_scan[k] * 6) as usize;
        for axis in 0..3 {
            if surf.owns_quad(c, axis) {
                let t = q.build_quad(c, axis);
                indices[at..at + 6].copy_from_slice(&t);
                at += 6;
            }
        }
    }
}

/// `vertex_normals`: area-weighted normals of dual vertices `0..count`, gathered per vertex from the
/// triangles that use it (the same order on every run, so results are reproducible).
pub fn vertex_normals(q: &Quads<'_>, vd_cube: &[u32], normals: &mut [[f32; 4]]) {
    let surf = &q.surf;
    for j in 0..surf.lat.params.count {
        let k = vd_cube[j as usize] as usize;
        let local = j - q.vd_scan[k];
        let c = surf.lat.slot_vertex(q.surf_cubes[k]);
        let fc = q.surf_case[k];
        let mut n = Vec3::ZERO;
        for e in 0..12 {
            if surf.edge_vd(fc, e) != local {
                continue;
            }
            let (ow, axis) = edge_owner(e);
            let o = c + ow;
            if !surf.owns_quad(o, axis) {
                continue;
            }
            let t = q.build_quad(o, axis);
            for f in 0..2 {
                let (i0, i1, i2) = (t[f * 3], t[f * 3 + 1], t[f * 3 + 2]);
                if i0 == j || i1 == j || i2 == j {
                    let p0 = xyz(q.vd_pos[i0 as usize]);
                    n += (xyz(q.vd_pos[i1 as usize]) - p0).cross(xyz(q.vd_pos[i2 as usize]) - p0);
                }
            }
        }
        let len = n.length();
        normals[j as usize] = vec4(if len > 0.0 { n / len } else { Vec3::ZERO }, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_owner_edge_lies_on_the_owners_corner_zero_edge() {
        // The owner's axis edge from its corner 0 must be lattice edge e of the cube at the origin.
        for e in 0..12u32 {
            let (o, axis) = edge_owner(e);
            let a = corner_offset(EDGE_A[e as usize]);
            let b = corner_offset(EDGE_B[e as usize]);
            let lo = a.min(b);
            assert_eq!(lo, o, "edge {e}: lower endpoint");
            assert_eq!((b - a).abs()[axis as usize], 1, "edge {e}: axis");
        }
    }
}
