//! What the extraction kernels (`proposal`, `brick_samples`, `layer_sdf`, `flexicubes`) share: the
//! parameter block and brick layout of `shaders/shared/lattice.wgsl` (CPU reference [`super::cpu::lattice`])
//! and the lattice's device arrays.

use crate::gpu::Buffer;

/// Vertices per brick edge.
pub const BRICK: u32 = 8;
/// Vertices (and cube slots) per brick.
pub const BRICK_VERTS: u64 = 512;

/// The shared push-constant block (`Params` in `shaders/shared/lattice.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LatticeParams {
    /// Cubes along x.
    pub res_x: u32,
    /// Cubes along y.
    pub res_y: u32,
    /// Cubes along z.
    pub res_z: u32,
    /// Items of this dispatch.
    pub count: u32,
    /// Bricks along x.
    pub nb_x: u32,
    /// Bricks along y.
    pub nb_y: u32,
    /// Bricks along z.
    pub nb_z: u32,
    /// First item of this dispatch (batching).
    pub base: u32,
    /// Coarse vertices along x.
    pub cres_x: u32,
    /// Coarse vertices along y.
    pub cres_y: u32,
    /// Coarse vertices along z.
    pub cres_z: u32,
    /// Layer level (0-4).
    pub level: u32,
    /// Proposal threshold: a coarse sample with sdf below it counts as inside.
    pub margin: f32,
    /// 1 when every brick is active.
    pub dense: u32,
    /// Kernel-specific word.
    pub aux0: u32,
    /// Kernel-specific word.
    pub aux1: u32,
}

impl LatticeParams {
    /// Parameters for a fine grid of `res` cubes per axis stored in bricks of `nb` per axis.
    pub fn new(res: [u32; 3], nb: [u32; 3]) -> LatticeParams {
        LatticeParams {
            res_x: res[0],
            res_y: res[1],
            res_z: res[2],
            nb_x: nb[0],
            nb_y: nb[1],
            nb_z: nb[2],
            ..Default::default()
        }
    }

    /// A copy covering items `base..base+count`.
    pub fn items(&self, base: u64, count: u64) -> LatticeParams {
        LatticeParams {
            base: base as u32,
            count: count as u32,
            ..*self
        }
    }
}

/// Bricks per axis for a grid of `res` cubes per axis (vertex dims rounded up to whole bricks).
pub fn brick_dims(res: [u32; 3]) -> [u32; 3] {
    res.map(|r| (r + 1).div_ceil(BRICK))
}

/// Coarse vertices per axis: coarse vertex c sits on fine vertex `min(2c, res)`.
pub fn coarse_dims(res: [u32; 3]) -> [u32; 3] {
    res.map(|r| r.div_ceil(2) + 1)
}

/// The sparse lattice's device arrays most extraction kernels read: the grid's axis coordinates (x then y
/// then z), the active bricks (slot -> brick index) and the brick -> slot map.
#[derive(Debug, Clone, Copy)]
pub struct LatticeBuffers<'a> {
    /// Axis coordinates, x then y then z.
    pub axes: &'a Buffer,
    /// Active bricks in brick order.
    pub bricks: &'a Buffer,
    /// Brick index -> slot, or `0xffffffff`.
    pub brick_slot: &'a Buffer,
}
