//! The FlexiCubes vertex/cube lattice, with the reference code's index order and coordinates.
//!
//! Vertices: `(res_x+1) x (res_y+1) x (res_z+1)`, index `(ix*(res_y+1) + iy)*(res_z+1) + iz` (x-major, z fastest).
//! Coordinate per axis: `(round(i/res * 1e5)/1e5 - 0.5) * scale` in float32.
//! Cubes: index `(cx*res_y + cy)*res_z + cz`; corner k has offsets `(k&1, (k>>1)&1, (k>>2)&1)`.

use crate::{Error, Result};

/// Largest resolution accepted on any axis (a 2048-voxel axis already needs tens of GB dense).
pub const MAX_RES: u32 = 2048;

/// A FlexiCubes grid: resolution in cubes per axis and the size of the box it spans (centred on the origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// Cubes per axis (x, y, z) in the model frame (z up).
    pub res: [u32; 3],
    /// Box size per axis; the box is `[-scale/2, scale/2]`.
    pub scale: [f32; 3],
}

impl GridSpec {
    /// The StdGEN box (1.4 x 1.4 x 2.1) at `res` cubes per axis.
    pub fn stdgen(res: [u32; 3]) -> Self {
        GridSpec {
            res,
            scale: [1.4, 1.4, 2.1],
        }
    }

    /// Checks that every axis has between 1 and [`MAX_RES`] cubes and a positive finite scale.
    pub fn validate(&self) -> Result<()> {
        for (axis, &r) in ["x", "y", "z"].iter().zip(&self.res) {
            if r == 0 || r > MAX_RES {
                return Err(Error::invalid(format!(
                    "grid resolution {axis}={r} is out of range (1..={MAX_RES}); grid {}x{}x{}",
                    self.res[0], self.res[1], self.res[2]
                )));
            }
        }
        for (axis, &s) in ["x", "y", "z"].iter().zip(&self.scale) {
            if !(s.is_finite() && s > 0.0) {
                return Err(Error::invalid(format!(
                    "grid scale {axis}={s} must be positive and finite"
                )));
            }
        }
        Ok(())
    }

    /// Vertices per axis (`res + 1`).
    pub fn vertex_dims(&self) -> [u32; 3] {
        [self.res[0] + 1, self.res[1] + 1, self.res[2] + 1]
    }

    /// Number of lattice vertices.
    pub fn n_vertices(&self) -> u64 {
        let d = self.vertex_dims();
        d[0] as u64 * d[1] as u64 * d[2] as u64
    }

    /// Number of cubes.
    pub fn n_cubes(&self) -> u64 {
        self.res[0] as u64 * self.res[1] as u64 * self.res[2] as u64
    }

    /// Linear vertex index of lattice coordinate `(ix, iy, iz)`.
    pub fn vertex_index(&self, i: [u32; 3]) -> u64 {
        let d = self.vertex_dims();
        (i[0] as u64 * d[1] as u64 + i[1] as u64) * d[2] as u64 + i[2] as u64
    }

    /// Lattice coordinate of linear vertex index `v`.
    pub fn vertex_coord(&self, v: u64) -> [u32; 3] {
        let d = self.vertex_dims();
        let iz = v % d[2] as u64;
        let t = v / d[2] as u64;
        [
            (t / d[1] as u64) as u32,
            (t % d[1] as u64) as u32,
            iz as u32,
        ]
    }

    /// Linear cube index of cube coordinate `(cx, cy, cz)`.
    pub fn cube_index(&self, c: [u32; 3]) -> u64 {
        (c[0] as u64 * self.res[1] as u64 + c[1] as u64) * self.res[2] as u64 + c[2] as u64
    }

    /// Cube coordinate of linear cube index `c`.
    pub fn cube_coord(&self, c: u64) -> [u32; 3] {
        let cz = c % self.res[2] as u64;
        let t = c / self.res[2] as u64;
        [
            (t / self.res[1] as u64) as u32,
            (t % self.res[1] as u64) as u32,
            cz as u32,
        ]
    }

    /// Coordinate of lattice index `i` on `axis`, exactly as the reference computes it (float32).
    pub fn axis_coord(&self, axis: usize, i: u32) -> f32 {
        axis_coord(i, self.res[axis], self.scale[axis])
    }

    /// Undeformed position of lattice vertex `i`.
    pub fn vertex_position(&self, i: [u32; 3]) -> [f32; 3] {
        [
            self.axis_coord(0, i[0]),
            self.axis_coord(1, i[1]),
            self.axis_coord(2, i[2]),
        ]
    }

    /// The grid's axis coordinates, x then y then z, computed exactly as the reference does: the table
    /// the lattice kernels read positions from.
    pub fn axis_table(&self) -> Vec<f32> {
        let mut t = Vec::new();
        for a in 0..3 {
            for i in 0..=self.res[a] {
                t.push(self.axis_coord(a, i));
            }
        }
        t
    }

    /// Lattice coordinate of corner `k` of cube `c`.
    pub fn cube_corner(c: [u32; 3], k: usize) -> [u32; 3] {
        [
            c[0] + (k & 1) as u32,
            c[1] + ((k >> 1) & 1) as u32,
            c[2] + ((k >> 2) & 1) as u32,
        ]
    }

    /// The vertex the reference's empty-shape fix calls the centre: `res//2 + 1` on every axis.
    pub fn center_vertex(&self) -> [u32; 3] {
        [
            self.res[0] / 2 + 1,
            self.res[1] / 2 + 1,
            self.res[2] / 2 + 1,
        ]
    }

    /// Whether lattice vertex `i` lies in the two-vertex-thick boundary shell of the empty-shape fix.
    pub fn is_boundary_vertex(&self, i: [u32; 3]) -> bool {
        let d = self.vertex_dims();
        (0..3).any(|a| i[a] < 2 || i[a] + 2 >= d[a])
    }

    /// Whether lattice vertex `i` is in the interior `[1:-1, 1:-1, 1:-1]` the empty-shape test looks at.
    pub fn is_interior_vertex(&self, i: [u32; 3]) -> bool {
        let d = self.vertex_dims();
        (0..3).all(|a| i[a] >= 1 && i[a] + 1 < d[a])
    }
}

/// `(round(i/res * 1e5)/1e5 - 0.5) * scale` in float32, as the reference builds its grid.
pub fn axis_coord(i: u32, res: u32, scale: f32) -> f32 {
    // torch: linspace-like i/res in float32, then round(x*1e5)/1e5 (round half to even), then shift and scale.
    let t = i as f32 / res as f32;
    let r = (t * 1e5f32).round_ties_even() / 1e5f32;
    (r - 0.5) * scale
}
