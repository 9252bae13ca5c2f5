//! CPU reference of `shaders/shared/lattice.wgsl`: the sparse brick lattice helpers shared by the
//! extraction kernels, over the same arrays and with the same index arithmetic.

use crate::kernels::lattice::LatticeParams;
use glam::{IVec3, UVec3, Vec3};

/// `NONE` of the WGSL: no slot / inactive brick.
pub const NONE: u32 = 0xffff_ffff;
/// `BRICK_VERTS` of the WGSL.
pub const BRICK_VERTS: u32 = 512;

/// The arrays the shared helpers read as globals in the WGSL (`params`, `bricks`, `brick_slot`, `axes`).
#[derive(Debug, Clone, Copy)]
pub struct Lattice<'a> {
    /// The push-constant block of the dispatch.
    pub params: LatticeParams,
    /// Active bricks in brick order (slot -> brick index).
    pub bricks: &'a [u32],
    /// Brick index -> slot, or [`NONE`].
    pub brick_slot: &'a [u32],
    /// Axis coordinates, x then y then z ([`crate::kernels::lattice::axis_table`]).
    pub axes: &'a [f32],
}

impl Lattice<'_> {
    /// The same lattice with another dispatch's parameters (a dispatch changes only the push constants).
    pub fn with(&self, params: LatticeParams) -> Self {
        Lattice { params, ..*self }
    }

    /// `in_lattice`.
    pub fn in_lattice(&self, v: IVec3) -> bool {
        in_lattice(&self.params, v)
    }

    /// `vertex_slot`: storage index of lattice vertex `v`, or [`NONE`] when its brick is not active (or `v`
    /// is off the lattice).
    pub fn vertex_slot(&self, v: IVec3) -> u32 {
        let params = &self.params;
        if !self.in_lattice(v) {
            return NONE;
        }
        let u = v.as_uvec3();
        let b = u >> UVec3::splat(3);
        let slot = self.brick_slot[((b.x * params.nb_y + b.y) * params.nb_z + b.z) as usize];
        if slot == NONE {
            return NONE;
        }
        let l = u & UVec3::splat(7);
        slot * BRICK_VERTS + (l.x * 8 + l.y) * 8 + l.z
    }

    /// `slot_vertex`: lattice coordinate of storage index `s`.
    pub fn slot_vertex(&self, s: u32) -> IVec3 {
        let params = &self.params;
        let b = self.bricks[(s / BRICK_VERTS) as usize];
        let bz = b % params.nb_z;
        let t = b / params.nb_z;
        let bv = UVec3::new(t / params.nb_y, t % params.nb_y, bz);
        let l = s % BRICK_VERTS;
        (bv * 8 + UVec3::new(l / 64, (l / 8) % 8, l % 8)).as_ivec3()
    }

    /// `grid_position`: undeformed position of lattice vertex `v` (clamped to the lattice).
    pub fn grid_position(&self, v: IVec3) -> Vec3 {
        grid_position(&self.params, self.axes, v)
    }
}

/// `in_lattice`: whether `v` is a vertex of the `(res+1)^3` lattice.
pub fn in_lattice(params: &LatticeParams, v: IVec3) -> bool {
    v.cmpge(IVec3::ZERO).all()
        && v.x <= params.res_x as i32
        && v.y <= params.res_y as i32
        && v.z <= params.res_z as i32
}

/// `grid_position`: undeformed position of lattice vertex `v`, clamped to the lattice.
pub fn grid_position(params: &LatticeParams, axes: &[f32], v: IVec3) -> Vec3 {
    let hi = IVec3::new(
        params.res_x as i32,
        params.res_y as i32,
        params.res_z as i32,
    );
    let u = v.clamp(IVec3::ZERO, hi).as_uvec3();
    Vec3::new(
        axes[u.x as usize],
        axes[(params.res_x + 1 + u.y) as usize],
        axes[(params.res_x + params.res_y + 2 + u.z) as usize],
    )
}

/// A `vec4<f32>` of the WGSL as stored in a buffer.
pub fn vec4(v: Vec3, w: f32) -> [f32; 4] {
    [v.x, v.y, v.z, w]
}

/// The xyz of a stored `vec4<f32>`.
pub fn xyz(v: [f32; 4]) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}
