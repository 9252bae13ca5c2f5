//! CPU reference of `shaders/view_depth.wgsl`: triangles rasterised into a pinhole view's depth buffer,
//! one triangle at a time, the kernel's steps in the kernel's order (see the shader's header for the exact
//! contract: pixel centres inside or on an edge, both windings, the smallest ray distance per pixel, its
//! low 3 bits holding the mesh's tag).

use crate::kernels::view_depth::ViewDepthParams;

fn edge(a: [f32; 2], b: [f32; 2], p: [f32; 2]) -> f32 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The depth (ray distance, low 3 bits cleared; +inf where empty) and tag of a depth buffer value.
pub fn unpack(v: u32) -> (f32, u8) {
    (f32::from_bits(v & !7), (v & 7) as u8)
}

/// Rasterises triangle `t` of `indices` (into `verts`: model frame xyz, the mesh's tag in w) into `depth`
/// (packed values as the kernel writes them, [`crate::kernels::view_depth::EMPTY`] where empty;
/// `params.width * params.height` of them), keeping the smaller value per pixel.
pub fn rasterise_triangle(
    params: &ViewDepthParams,
    verts: &[[f32; 4]],
    indices: &[u32],
    t: usize,
    depth: &mut [u32],
) {
    let p = params;
    let o = [p.pos_x, p.pos_y, p.pos_z];
    let right = [p.right_x, p.right_y, p.right_z];
    let down = [p.down_x, p.down_y, p.down_z];
    let fwd = [p.fwd_x, p.fwd_y, p.fwd_z];
    let mut s = [[0f32; 2]; 3];
    let mut z = [0f32; 3];
    for c in 0..3 {
        let v = verts[indices[t * 3 + c] as usize];
        let d = [v[0] - o[0], v[1] - o[1], v[2] - o[2]];
        let zc = dot(d, fwd);
        if zc.is_nan() || zc <= p.near {
            return;
        }
        z[c] = zc;
        s[c] = [
            p.cx + p.fx * (dot(d, right) / zc),
            p.cy + p.fy * (dot(d, down) / zc),
        ];
    }
    let tag = verts[indices[t * 3] as usize][3].clamp(0.0, 7.0) as u32;
    let area = edge(s[0], s[1], s[2]);
    if !(area.abs() > 0.0 && area.abs() <= 3.0e38) {
        return;
    }
    let sign = if area < 0.0 { -1.0 } else { 1.0 };
    let (w, h) = (p.width as f32, p.height as f32);
    let lo = [0, 1].map(|k| s[0][k].min(s[1][k]).min(s[2][k]));
    let hi = [0, 1].map(|k| s[0][k].max(s[1][k]).max(s[2][k]));
    let x0 = (lo[0] - 0.5).ceil().clamp(0.0, w) as u32;
    let x1 = ((hi[0] - 0.5).floor() + 1.0).clamp(0.0, w) as u32;
    let y0 = (lo[1] - 0.5).ceil().clamp(0.0, h) as u32;
    let y1 = ((hi[1] - 0.5).floor() + 1.0).clamp(0.0, h) as u32;
    let aa = area.abs();
    for j in y0..y1 {
        for i in x0..x1 {
            let q = [i as f32 + 0.5, j as f32 + 0.5];
            let l0 = sign * edge(s[1], s[2], q);
            let l1 = sign * edge(s[2], s[0], q);
            let l2 = sign * edge(s[0], s[1], q);
            if l0 >= 0.0 && l1 >= 0.0 && l2 >= 0.0 {
                let inv = (l0 / aa) / z[0] + (l1 / aa) / z[1] + (l2 / aa) / z[2];
                let a = (q[0] - p.cx) / p.fx;
                let b = (q[1] - p.cy) / p.fy;
                let dd = (1.0 / inv) * (1.0 + a * a + b * b).sqrt();
                let k = (j * p.width + i) as usize;
                // The kernel's atomicMin on the bits; NaN bits are larger than +inf's, so NaN never wins.
                depth[k] = depth[k].min((dd.to_bits() & !7) | tag);
            }
        }
    }
}

/// The depth buffer of every triangle of `indices` seen through `params` (`params.base`/`count` are ignored).
pub fn rasterise(params: &ViewDepthParams, verts: &[[f32; 4]], indices: &[u32]) -> Vec<u32> {
    let mut depth =
        vec![crate::kernels::view_depth::EMPTY; (params.width * params.height) as usize];
    for t in 0..indices.len() / 3 {
        rasterise_triangle(params, verts, indices, t, &mut depth);
    }
    depth
}
