//! CPU reference of `shaders/conv_transpose.wgsl`: ConvTranspose2d with kernel 2 and stride 2 (the
//! triplane upsampler), reading channels-last transformer tokens.

/// `x`: tokens `[n, h*wd, cin]` (token = y*wd + x); `w`: PyTorch ConvTranspose2d weight `[cin, cout, 2, 2]`;
/// `b`: `[cout]`. Returns `[n, cout, 2h, 2wd]` with
/// `out[o, 2y+i, 2x+j] = b[o] + sum_c x[c, y, x] * w[c, o, i, j]` (stride 2 = kernel: no overlaps).
#[allow(clippy::too_many_arguments)]
pub fn conv_transpose2x2(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    n: usize,
    h: usize,
    wd: usize,
    cin: usize,
    cout: usize,
) -> Vec<f32> {
    let (oh, ow) = (2 * h, 2 * wd);
    let mut out = vec![0.0f32; n * cout * oh * ow];
    for v in 0..n {
        for t in 0..h * wd {
            let (y, xx) = (t / wd, t % wd);
            let xs = &x[(v * h * wd + t) * cin..][..cin];
            // k = (o, i, j) flattened, matching the weight's inner layout (and the kernel's lanes).
            for k in 0..cout * 4 {
                let mut acc = 0.0f32;
                for (c, &xc) in xs.iter().enumerate() {
                    acc += xc * w[c * cout * 4 + k];
                }
                let (o, i, j) = (k / 4, (k / 2) % 2, k % 2);
                out[((v * cout + o) * oh + 2 * y + i) * ow + 2 * xx + j] = acc + b[o];
            }
        }
    }
    out
}
