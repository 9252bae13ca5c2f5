//! CPU reference of `shaders/upsample_nearest.wgsl`: nearest x2 upsampling of `[planes, H, W]`.

/// `[planes, h, w]` to `[planes, 2h, 2w]`, output `(oy, ox)` = input `(oy / 2, ox / 2)`.
pub fn upsample_nearest(x: &[f32], planes: usize, h: usize, w: usize) -> Vec<f32> {
    let w2 = 2 * w;
    let plane_out = 2 * h * w2;
    let mut out = vec![0.0f32; planes * plane_out];
    // One iteration per invocation of the kernel.
    for (i, o) in out.iter_mut().enumerate() {
        let plane = i / plane_out;
        let r = i % plane_out;
        let (oy, ox) = (r / w2, r % w2);
        *o = x[(plane * h + oy / 2) * w + ox / 2];
    }
    out
}
