//! CPU reference of `shaders/triplane_sample.wgsl`: bilinear triplane features at 3-D points
//! (`sample_from_planes` with box_warp 2: `grid_sample(bilinear, zeros, align_corners=False)`).

/// The (u, v) = (width, height) coordinates of point `p` in plane `plane`: 0 = (x, y), 1 = (x, z),
/// 2 = (z, y).
pub fn plane_uv(p: [f32; 3], plane: usize) -> (f32, f32) {
    match plane {
        0 => (p[0], p[1]),
        1 => (p[0], p[2]),
        _ => (p[2], p[1]),
    }
}

/// Samples planes `[3, c, r, r]` at `points` -> `[m, 3c]` = concat(plane 0's c, plane 1's c, plane 2's c).
/// Pixel coordinate `((u + 1) * r - 1) / 2`; taps outside the plane contribute zero.
pub fn sample_triplanes(planes: &[f32], c: usize, r: usize, points: &[[f32; 3]]) -> Vec<f32> {
    let mut out = vec![0.0f32; points.len() * 3 * c];
    let rf = r as f32;
    for (m, &p) in points.iter().enumerate() {
        for plane in 0..3 {
            let (u, v) = plane_uv(p, plane);
            let ix = ((u + 1.0) * rf - 1.0) * 0.5;
            let iy = ((v + 1.0) * rf - 1.0) * 0.5;
            let (x0, y0) = (ix.floor(), iy.floor());
            let (fx, fy) = (ix - x0, iy - y0);
            let taps = [
                (x0, y0, (1.0 - fx) * (1.0 - fy)),
                (x0 + 1.0, y0, fx * (1.0 - fy)),
                (x0, y0 + 1.0, (1.0 - fx) * fy),
                (x0 + 1.0, y0 + 1.0, fx * fy),
            ];
            for ch in 0..c {
                let base = (plane * c + ch) * r * r;
                let mut acc = 0.0f32;
                for &(tx, ty, wt) in &taps {
                    if tx >= 0.0 && ty >= 0.0 && tx < rf && ty < rf {
                        acc += planes[base + ty as usize * r + tx as usize] * wt;
                    }
                }
                out[(m * 3 + plane) * c + ch] = acc;
            }
        }
    }
    out
}
