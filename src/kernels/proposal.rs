//! Host side of `shaders/proposal.wgsl`: the coarse-to-fine proposal on the brick lattice (CPU reference
//! [`super::cpu::proposal`]). Every entry point runs over `params.count` items from `params.base`.

use super::lattice::LatticeParams;
use crate::gpu::{Buffer, Recorder};
use crate::{check_params, kernel_def, Result};

check_params!(
    proposal::coarse_points,
    LatticeParams {
        res_x,
        res_y,
        res_z,
        count,
        nb_x,
        nb_y,
        nb_z,
        base,
        cres_x,
        cres_y,
        cres_z,
        level,
        margin,
        dense,
        aux0,
        aux1
    }
);
check_params!(
    proposal::coarse_inside,
    LatticeParams {
        count,
        base,
        margin
    }
);
check_params!(
    proposal::mark_bricks,
    LatticeParams {
        count,
        nb_y,
        nb_z,
        cres_x,
        cres_y,
        cres_z
    }
);
check_params!(proposal::compact_bricks, LatticeParams { count });

/// Records `coarse_points`: the positions of coarse vertices `base..base+count` (fine vertex
/// `min(2c, res)` per axis).
pub fn record_coarse_points<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    axes: &'a Buffer,
    points: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(proposal::coarse_points),
        &[axes.all(), points.all()],
        params,
        u64::from(params.count),
    )
}

/// Records `coarse_inside`: `coarse_flags[base + i] = 1` where sample i is inside by the margin.
pub fn record_coarse_inside<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    samples: &'a Buffer,
    coarse_flags: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(proposal::coarse_inside),
        &[samples.all(), coarse_flags.all()],
        params,
        u64::from(params.count),
    )
}

/// Records `mark_bricks`: marks the fine bricks whose 3x3x3-dilated, nearest-upsampled coarse
/// mask is set.
pub fn record_mark_bricks<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    coarse_flags: &'a Buffer,
    brick_flags: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(proposal::mark_bricks),
        &[coarse_flags.all(), brick_flags.all()],
        params,
        u64::from(params.count),
    )
}

/// Records `compact_bricks`: the active bricks in brick order and the brick -> slot map, from
/// the flags and their scan.
pub fn record_compact_bricks<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    brick_flags: &'a Buffer,
    brick_scan: &'a Buffer,
    bricks: &'a Buffer,
    brick_slot: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(proposal::compact_bricks),
        &[
            brick_flags.all(),
            brick_scan.all(),
            bricks.all(),
            brick_slot.all(),
        ],
        params,
        u64::from(params.count),
    )
}
