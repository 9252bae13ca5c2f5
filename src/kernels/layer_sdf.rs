//! Host side of `shaders/layer_sdf.wgsl`: the per-layer SDF and the empty-shape counters (CPU reference
//! [`super::cpu::layer_sdf`]). Every entry point runs over `params.count` items from `params.base`.

use super::lattice::{LatticeBuffers, LatticeParams};
use crate::gpu::{Buffer, BufferSlice, Recorder};
use crate::{check_params, kernel_def, Result};

check_params!(
    layer_sdf::layer_sdf,
    LatticeParams {
        res_x,
        res_y,
        res_z,
        count,
        nb_y,
        nb_z,
        base,
        level,
        aux0
    }
);
check_params!(
    layer_sdf::empty_fix,
    LatticeParams {
        count,
        base,
        aux0,
        aux1
    }
);

/// Records `layer_sdf`: level `params.level`'s sdf of the slots, with `counters` = [#interior >
/// 0, #interior < 0, order-key min, order-key max] updated atomically. `vsem` is a window starting at
/// storage index `aux0` covering the dispatched slots and their 6-neighbours (the whole array with
/// `aux0 = 0`).
pub fn record_layer_sdf<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    vsdf: &'a Buffer,
    vsem: BufferSlice<'a>,
    lsdf: &'a Buffer,
    counters: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(layer_sdf::layer_sdf),
        &[
            lat.bricks.all(),
            lat.brick_slot.all(),
            vsdf.all(),
            vsem,
            lsdf.all(),
            counters.all(),
        ],
        params,
        u64::from(params.count),
    )
}

/// Records `empty_fix`: the reference's empty-shape fix (centre `aux0`, boundary shell `aux1`,
/// f32 bits) on a dense lattice.
pub fn record_empty_fix<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    lsdf: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(layer_sdf::empty_fix),
        &[lat.bricks.all(), lsdf.all()],
        params,
        u64::from(params.count),
    )
}
