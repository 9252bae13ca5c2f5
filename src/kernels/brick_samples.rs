//! Host side of `shaders/brick_samples.wgsl`: field points of the active bricks and the scatter of their samples (CPU reference
//! [`super::cpu::brick_samples`]). Every entry point runs over `params.count` items from `params.base`.

// Each recorder takes the entry point's bindings by name, as the WGSL declares them.
#![allow(clippy::too_many_arguments)]

use super::lattice::{LatticeBuffers, LatticeParams};
use crate::gpu::{Buffer, Recorder};
use crate::{check_params, kernel_def, Result};

check_params!(
    brick_samples::brick_points,
    LatticeParams {
        res_x,
        res_y,
        res_z,
        count,
        nb_y,
        nb_z,
        base
    }
);
check_params!(
    brick_samples::scatter_samples,
    LatticeParams { count, base }
);

/// Records `brick_points`: the positions of slots `base..base+count`.
pub fn record_brick_points<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    points: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(brick_samples::brick_points),
        &[lat.axes.all(), lat.bricks.all(), points.all()],
        params,
        u64::from(params.count),
    )
}

/// Records `scatter_samples`: sample i into slot `base + i` of the per-vertex sdf, semantics
/// and deformation.
pub fn record_scatter_samples<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    samples: &'a Buffer,
    vsdf: &'a Buffer,
    vsem: &'a Buffer,
    vdef: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(brick_samples::scatter_samples),
        &[
            lat.bricks.all(),
            samples.all(),
            vsdf.all(),
            vsem.all(),
            vdef.all(),
        ],
        params,
        u64::from(params.count),
    )
}
