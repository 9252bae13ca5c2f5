//! Host side of `shaders/brick_samples.wgsl`: field points of the active bricks and the scatter of their samples (CPU reference
//! [`super::cpu::brick_samples`]). Every entry point runs over `params.count` items from `params.base`.

// Each recorder takes the entry point's bindings by name, as the WGSL declares them.
#![allow(clippy::too_many_arguments)]

use super::lattice::{LatticeBuffers, LatticeParams};
use crate::gpu::{Buffer, BufferSlice, Recorder};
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
    LatticeParams { count, base, aux0 }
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
/// and deformation. `vsem` and `vdef` are windows starting at storage index `aux0` (bind the whole arrays
/// with `aux0 = 0`, or a slice of them whose first element is slot `aux0`).
pub fn record_scatter_samples<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    samples: &'a Buffer,
    vsdf: &'a Buffer,
    vsem: BufferSlice<'a>,
    vdef: BufferSlice<'a>,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(brick_samples::scatter_samples),
        &[lat.bricks.all(), samples.all(), vsdf.all(), vsem, vdef],
        params,
        u64::from(params.count),
    )
}
