//! CPU reference of `shaders/grid_field.wgsl`: the replay field's nearest-vertex lookup and its cube-weight
//! table lookup.

use crate::kernels::grid_field::GridFieldParams;
use crate::kernels::{FieldSample, N_CUBE_WEIGHTS};

/// `nearest`: the lattice index nearest to coordinate `p` on an axis of `res` cubes over `[-scale/2,
/// scale/2]`, clamped to the lattice. WGSL's `round` rounds half to even; NaN maps to 0.
pub fn nearest(p: f32, res: u32, scale: f32) -> u32 {
    ((p / scale + 0.5) * res as f32)
        .round_ties_even()
        .clamp(0.0, res as f32) as u32
}

/// Entry point `eval_points`: each point gets the table sample of its nearest lattice vertex. Extra
/// entries of the longer slice are left untouched.
pub fn eval_points(
    params: &GridFieldParams,
    points: &[[f32; 3]],
    table: &[FieldSample],
    samples: &mut [FieldSample],
) {
    for (p, o) in points.iter().zip(samples.iter_mut()) {
        let i = [
            nearest(p[0], params.res_x, params.scale_x),
            nearest(p[1], params.res_y, params.scale_y),
            nearest(p[2], params.res_z, params.scale_z),
        ];
        *o = table[((i[0] * (params.res_y + 1) + i[1]) * (params.res_z + 1) + i[2]) as usize];
    }
}

/// Entry point `cube_weights`: rows of `table_weights` by cube id; ids past the grid (or an empty table:
/// no learned weights) give zeros.
pub fn cube_weights(
    params: &GridFieldParams,
    cubes: &[u32],
    table_weights: &[[f32; N_CUBE_WEIGHTS]],
    weights: &mut [[f32; N_CUBE_WEIGHTS]],
) {
    let n_cubes = params.res_x * params.res_y * params.res_z;
    for (&c, o) in cubes.iter().zip(weights.iter_mut()) {
        *o = if c < n_cubes {
            table_weights
                .get(c as usize)
                .copied()
                .unwrap_or([0.0; N_CUBE_WEIGHTS])
        } else {
            [0.0; N_CUBE_WEIGHTS]
        };
    }
}
