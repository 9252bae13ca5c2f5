//! CPU reference of `shaders/pos_resize.wgsl`: the ViT position-table resize (HF `interpolate_pos_encoding`),
//! i.e. PyTorch `upsample_bicubic2d` with A = -0.75, align_corners=False and a *scale factor* of
//! `(n + 0.1) / n0`, in PyTorch's f32 formulas.

/// The source-coordinate scale PyTorch derives from the scale factor: `(float)(1.0 / scale_factor)`,
/// computed in f64 and rounded once (shared with the host module so both paths use the same f32).
pub fn pos_resize_scale(n0: usize, n: usize) -> f32 {
    let scale_factor = (n as f64 + 0.1) / n0 as f64;
    (1.0 / scale_factor) as f32
}

/// Cubic convolution weight for |x| <= 1 (PyTorch `cubic_convolution1`).
fn cubic1(x: f32, a: f32) -> f32 {
    ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
}

/// Cubic convolution weight for 1 < |x| < 2 (PyTorch `cubic_convolution2`).
fn cubic2(x: f32, a: f32) -> f32 {
    ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
}

/// The four tap weights for fractional offset `t` (PyTorch `get_cubic_upsample_coefficients`).
pub(crate) fn cubic_coeffs(t: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let x2 = 1.0 - t;
    [
        cubic2(t + 1.0, A),
        cubic1(t, A),
        cubic1(x2, A),
        cubic2(x2 + 1.0, A),
    ]
}

/// Tap base index and fractional offset of source coordinate `src` (PyTorch `guard_index_and_lambda`:
/// the index never passes the last row, the offset stays in [0, 1]).
pub(crate) fn tap_base(src: f32, size: usize) -> (i64, f32) {
    let i = (src.floor() as i64).min(size as i64 - 1);
    (i, (src - i as f32).clamp(0.0, 1.0))
}

/// Resizes a `[n0*n0, d]` table (row-major (h, w)) to `[n*n, d]`.
/// `src = scale * (dst + 0.5) - 0.5`; taps at `floor(src) - 1 ..= floor(src) + 2`, clamped to the border.
pub fn resize_pos_table(table: &[f32], n0: usize, n: usize, d: usize) -> Vec<f32> {
    let scale = pos_resize_scale(n0, n);
    let last = n0 as i64 - 1;
    let mut out = vec![0.0f32; n * n * d];
    for oy in 0..n {
        let sy = scale * (oy as f32 + 0.5) - 0.5;
        let (iy, ty) = tap_base(sy, n0);
        let wy = cubic_coeffs(ty);
        for ox in 0..n {
            let sx = scale * (ox as f32 + 0.5) - 0.5;
            let (ix, tx) = tap_base(sx, n0);
            let wx = cubic_coeffs(tx);
            for c in 0..d {
                let mut acc = 0.0f32;
                for (ky, &wyk) in wy.iter().enumerate() {
                    let yy = (iy - 1 + ky as i64).clamp(0, last) as usize;
                    let mut row = 0.0f32;
                    for (kx, &wxk) in wx.iter().enumerate() {
                        let xx = (ix - 1 + kx as i64).clamp(0, last) as usize;
                        row += table[(yy * n0 + xx) * d + c] * wxk;
                    }
                    acc += row * wyk;
                }
                out[(oy * n + ox) * d + c] = acc;
            }
        }
    }
    out
}
