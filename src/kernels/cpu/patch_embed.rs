//! CPU reference of `shaders/patch_embed.wgsl`: the ViT patch embedding, a Conv2d(3, d, p, stride p).

/// Images `[n, 3, h, wd]`, weight `[d, 3, p, p]`, bias `[d]` -> tokens `[n, (h/p)*(wd/p), d]`, tokens
/// row-major over the patch grid (h, w) as the ViT flattens them. Partial patches at the border are dropped,
/// as a stride-p convolution without padding does.
#[allow(clippy::too_many_arguments)]
pub fn patch_embed(
    img: &[f32],
    w: &[f32],
    b: &[f32],
    n: usize,
    h: usize,
    wd: usize,
    p: usize,
    d: usize,
) -> Vec<f32> {
    let (gh, gw) = (h / p, wd / p);
    let tokens = gh * gw;
    let mut out = vec![0.0f32; n * tokens * d];
    for v in 0..n {
        for t in 0..tokens {
            let (ty, tx) = (t / gw, t % gw);
            for o in 0..d {
                let mut acc = 0.0f32;
                for c in 0..3 {
                    for ky in 0..p {
                        let irow = ((v * 3 + c) * h + ty * p + ky) * wd + tx * p;
                        let wrow = ((o * 3 + c) * p + ky) * p;
                        for kx in 0..p {
                            acc += img[irow + kx] * w[wrow + kx];
                        }
                    }
                }
                out[(v * tokens + t) * d + o] = acc + b[o];
            }
        }
    }
    out
}
