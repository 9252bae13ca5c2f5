//! CPU reference of `shaders/proposal.wgsl`: coarse points, inside flags, the dilated brick marking and
//! the compaction of active bricks. Each entry point runs its threads `0..params.count` in order.

use super::lattice::{grid_position, vec4, NONE};
use crate::kernels::lattice::LatticeParams;
use crate::kernels::FieldSample;
use glam::{IVec3, UVec3};

/// `coarse_to_fine`: coarse vertex `c` sits on fine vertex `min(2c, res)`.
pub fn coarse_to_fine(c: u32, res: u32) -> u32 {
    (2 * c).min(res)
}

/// `coarse_points`: points of coarse vertices `base..base+count` into `points[0..count]`.
pub fn coarse_points(params: &LatticeParams, axes: &[f32], points: &mut [[f32; 4]]) {
    for t in 0..params.count {
        let c = params.base + t;
        let cz = c % params.cres_z;
        let r = c / params.cres_z;
        let v = UVec3::new(
            coarse_to_fine(r / params.cres_y, params.res_x),
            coarse_to_fine(r % params.cres_y, params.res_y),
            coarse_to_fine(cz, params.res_z),
        );
        points[t as usize] = vec4(grid_position(params, axes, v.as_ivec3()), 0.0);
    }
}

/// `coarse_inside`: inside flag (sdf below the margin) of coarse vertices `base..base+count`.
pub fn coarse_inside(params: &LatticeParams, samples: &[FieldSample], coarse_flags: &mut [u32]) {
    for t in 0..params.count {
        coarse_flags[(params.base + t) as usize] =
            u32::from(samples[t as usize].sdf < params.margin);
    }
}

/// `mark_bricks`: a brick is active when a coarse vertex in `4b-1..=4b+5` (clamped) is inside.
pub fn mark_bricks(params: &LatticeParams, coarse_flags: &[u32], brick_flags: &mut [u32]) {
    for t in 0..params.count {
        let bz = t % params.nb_z;
        let r = t / params.nb_z;
        let b = IVec3::new(
            (r / params.nb_y) as i32,
            (r % params.nb_y) as i32,
            bz as i32,
        );
        let hi = IVec3::new(
            params.cres_x as i32 - 1,
            params.cres_y as i32 - 1,
            params.cres_z as i32 - 1,
        );
        let lo = (b * 4 - IVec3::ONE).clamp(IVec3::ZERO, hi);
        let up = (b * 4 + IVec3::splat(5)).clamp(IVec3::ZERO, hi);
        let mut hit = 0u32;
        for x in lo.x..=up.x {
            for y in lo.y..=up.y {
                for z in lo.z..=up.z {
                    let c = (x as u32 * params.cres_y + y as u32) * params.cres_z + z as u32;
                    hit |= coarse_flags[c as usize];
                }
            }
        }
        brick_flags[t as usize] = hit;
    }
}

/// `compact_bricks`: active bricks to a list (in brick order) and the brick -> slot table.
pub fn compact_bricks(
    params: &LatticeParams,
    brick_flags: &[u32],
    brick_scan: &[u32],
    bricks: &mut [u32],
    brick_slot: &mut [u32],
) {
    for t in 0..params.count {
        let ti = t as usize;
        if brick_flags[ti] != 0 {
            let s = brick_scan[ti];
            bricks[s as usize] = t;
            brick_slot[ti] = s;
        } else {
            brick_slot[ti] = NONE;
        }
    }
}
