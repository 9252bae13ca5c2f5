//! Host side of `shaders/flexicubes.wgsl`: FlexiCubes on the sparse lattice as a chain of passes compacted by scans in between (CPU reference
//! [`super::cpu::flexicubes`]). Every entry point runs over `params.count` items from `params.base`.

// Each recorder takes the entry point's bindings by name, as the WGSL declares them.
#![allow(clippy::too_many_arguments)]

use super::lattice::{LatticeBuffers, LatticeParams};
use crate::gpu::{Buffer, BufferSlice, Recorder};
use crate::{check_params, kernel_def, Result};

check_params!(
    flexicubes::surface_cubes,
    LatticeParams {
        res_x,
        res_y,
        res_z,
        count
    }
);
check_params!(
    flexicubes::dual_vertices,
    LatticeParams { count, base, aux0 }
);
check_params!(flexicubes::vertex_normals, LatticeParams { count });

/// Records `surface_cubes`: `surf_flags[slot] = 1` for cubes whose corners change sign.
pub fn record_surface_cubes<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    lsdf: &'a Buffer,
    surf_flags: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(flexicubes::surface_cubes),
        &[
            lat.bricks.all(),
            lat.brick_slot.all(),
            lsdf.all(),
            surf_flags.all(),
        ],
        params,
        u64::from(params.count),
    )
}

/// Records `compact_cubes`: the surface cubes in slot order (`surf_cubes`, their grid cube ids
/// `surf_ids`) and the slot -> surface index map `cube_surf`.
pub fn record_compact_cubes<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    surf_flags: &'a Buffer,
    surf_scan: &'a Buffer,
    surf_cubes: &'a Buffer,
    cube_surf: &'a Buffer,
    surf_ids: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(flexicubes::compact_cubes),
        &[
            lat.bricks.all(),
            surf_flags.all(),
            surf_scan.all(),
            surf_cubes.all(),
            cube_surf.all(),
            surf_ids.all(),
        ],
        params,
        u64::from(params.count),
    )
}

/// Records `count_vd`: each surface cube's final DMC case and dual-vertex count.
pub fn record_count_vd<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    lsdf: &'a Buffer,
    dmc: &'a Buffer,
    surf_cubes: &'a Buffer,
    surf_case: &'a Buffer,
    counts: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(flexicubes::count_vd),
        &[
            lat.bricks.all(),
            lat.brick_slot.all(),
            lsdf.all(),
            dmc.all(),
            surf_cubes.all(),
            surf_case.all(),
            counts.all(),
        ],
        params,
        u64::from(params.count),
    )
}

/// Records `dual_vertices`: the dual vertices of surface cubes `base..base+count` (beta-weighted means
/// of alpha-weighted edge crossings) at their scanned positions, and the surface cube of each. `vdef` is a
/// window starting at storage index `aux0` covering those cubes' corners (the whole array with `aux0 = 0`).
pub fn record_dual_vertices<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    lsdf: &'a Buffer,
    vdef: BufferSlice<'a>,
    dmc: &'a Buffer,
    surf_cubes: &'a Buffer,
    weights: &'a Buffer,
    surf_case: &'a Buffer,
    vd_scan: &'a Buffer,
    vd_pos: &'a Buffer,
    vd_cube: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(flexicubes::dual_vertices),
        &[
            lat.bricks.all(),
            lat.brick_slot.all(),
            lat.axes.all(),
            lsdf.all(),
            vdef,
            dmc.all(),
            surf_cubes.all(),
            weights.all(),
            surf_case.all(),
            vd_scan.all(),
            vd_pos.all(),
            vd_cube.all(),
        ],
        params,
        u64::from(params.count),
    )
}

/// Records `count_quads`: the quads each surface cube owns (sign-changing edges from its corner 0).
pub fn record_count_quads<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    lsdf: &'a Buffer,
    surf_cubes: &'a Buffer,
    counts: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(flexicubes::count_quads),
        &[
            lat.bricks.all(),
            lat.brick_slot.all(),
            lsdf.all(),
            surf_cubes.all(),
            counts.all(),
        ],
        params,
        u64::from(params.count),
    )
}

/// Records `emit_quads`: two triangles per owned quad at the scanned positions, split by the
/// gamma rule.
pub fn record_emit_quads<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    lsdf: &'a Buffer,
    dmc: &'a Buffer,
    surf_cubes: &'a Buffer,
    cube_surf: &'a Buffer,
    surf_case: &'a Buffer,
    vd_scan: &'a Buffer,
    vd_pos: &'a Buffer,
    quad_scan: &'a Buffer,
    indices: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(flexicubes::emit_quads),
        &[
            lat.bricks.all(),
            lat.brick_slot.all(),
            lsdf.all(),
            dmc.all(),
            surf_cubes.all(),
            cube_surf.all(),
            surf_case.all(),
            vd_scan.all(),
            vd_pos.all(),
            quad_scan.all(),
            indices.all(),
        ],
        params,
        u64::from(params.count),
    )
}

/// Records `vertex_normals`: area-weighted unit normals of dual vertices `base..base+count`,
/// gathered from the quads around each (no float atomics).
pub fn record_vertex_normals<'a>(
    rec: &mut Recorder<'a>,
    params: &LatticeParams,
    lat: &LatticeBuffers<'a>,
    lsdf: &'a Buffer,
    dmc: &'a Buffer,
    surf_cubes: &'a Buffer,
    cube_surf: &'a Buffer,
    surf_case: &'a Buffer,
    vd_scan: &'a Buffer,
    vd_pos: &'a Buffer,
    vd_cube: &'a Buffer,
    normals: &'a Buffer,
) -> Result<()> {
    rec.dispatch(
        &kernel_def!(flexicubes::vertex_normals),
        &[
            lat.bricks.all(),
            lat.brick_slot.all(),
            lsdf.all(),
            dmc.all(),
            surf_cubes.all(),
            cube_surf.all(),
            surf_case.all(),
            vd_scan.all(),
            vd_pos.all(),
            vd_cube.all(),
            normals.all(),
        ],
        params,
        u64::from(params.count),
    )
}
