//! CPU reference of `shaders/field_points.wgsl`: the point sets the triplane decoder samples.

use crate::field::GridSpec;

/// Coordinate given to the corners of cube ids past the grid: outside every plane, so features are zero.
pub const OUTSIDE: f32 = 4.0;

/// Entry point `pack`: `points[base..base + count]` (xyz of vec4) -> `[count, 3]`.
pub fn pack(points: &[[f32; 4]], base: usize, count: usize) -> Vec<f32> {
    let mut out = vec![0f32; count * 3];
    for i in 0..count {
        let p = points[base + i];
        out[i * 3] = p[0];
        out[i * 3 + 1] = p[1];
        out[i * 3 + 2] = p[2];
    }
    out
}

/// Entry point `cube_corners`: the 8 undeformed corners of cubes `cubes[base..base + count]` of `grid`
/// -> `[8 * count, 3]` (corner k of cube i at row 8i + k).
pub fn cube_corners(grid: &GridSpec, cubes: &[u32], base: usize, count: usize) -> Vec<f32> {
    let mut out = vec![0f32; count * 24];
    for idx in 0..count * 8 {
        let c = cubes[base + idx / 8];
        let k = idx % 8;
        let p = if u64::from(c) < grid.n_cubes() {
            let cc = grid.cube_coord(u64::from(c));
            grid.vertex_position(GridSpec::cube_corner(cc, k))
        } else {
            [OUTSIDE; 3]
        };
        out[idx * 3..idx * 3 + 3].copy_from_slice(&p);
    }
    out
}
