//! CPU reference of `shaders/field_points.wgsl`: the point sets the triplane decoder samples.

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

/// Entry point `cube_corners`: the 8 undeformed corners of cubes `cubes[base..base + count]` of a grid of
/// `res` cubes per axis whose axis coordinates are `axes` (x then y then z) -> `[8 * count, 3]` (corner k
/// of cube i at row 8i + k).
pub fn cube_corners(
    res: [u32; 3],
    axes: &[f32],
    cubes: &[u32],
    base: usize,
    count: usize,
) -> Vec<f32> {
    let mut out = vec![0f32; count * 24];
    let n_cubes = res[0] * res[1] * res[2];
    for idx in 0..count * 8 {
        let c = cubes[base + idx / 8];
        let k = (idx % 8) as u32;
        let mut p = [OUTSIDE; 3];
        if c < n_cubes {
            let cz = c % res[2];
            let t = c / res[2];
            let cy = t % res[1];
            let cx = t / res[1];
            let vx = cx + (k & 1);
            let vy = cy + ((k >> 1) & 1);
            let vz = cz + ((k >> 2) & 1);
            p = [
                axes[vx as usize],
                axes[(res[0] + 1 + vy) as usize],
                axes[(res[0] + res[1] + 2 + vz) as usize],
            ];
        }
        out[idx * 3..idx * 3 + 3].copy_from_slice(&p);
    }
    out
}
