//! CPU reference of `shaders/decoder_out.wgsl`: the triplane decoder's output transforms.

use crate::kernels::{FieldSample, N_CLASSES, N_CUBE_WEIGHTS};

/// Values per row of the decoder heads buffer: sdf, rgb logits (3), raw deformation (3), semantic logits (4).
pub const HEADS: usize = 11;
/// Column of the sdf head.
pub const HEAD_SDF: usize = 0;
/// First column of the rgb logits.
pub const HEAD_RGB: usize = 1;
/// First column of the raw deformation.
pub const HEAD_DEFORMATION: usize = 4;
/// First column of the semantic logits.
pub const HEAD_SEMANTIC: usize = 7;

/// `tanh` as the kernel writes it (`(1 - e^-2|x|) / (1 + e^-2|x|)` with the sign restored), which never
/// overflows.
pub fn tanh_stable(x: f32) -> f32 {
    let e = (-2.0 * x.abs()).exp();
    let t = (1.0 - e) / (1.0 + e);
    if x < 0.0 {
        -t
    } else {
        t
    }
}

/// Entry point `samples_main`: row `i` of `heads` (`[n, HEADS]`) -> `samples[base + i]`.
pub fn samples(heads: &[f32], base: usize, deformation_scale: f32, samples: &mut [FieldSample]) {
    let n = heads.len() / HEADS;
    for i in 0..n {
        let h = &heads[i * HEADS..][..HEADS];
        let lg = &h[HEAD_SEMANTIC..][..N_CLASSES];
        let m = lg.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut e = [0f32; N_CLASSES];
        let mut sum = 0f32;
        for s in 0..N_CLASSES {
            e[s] = (lg[s] - m).exp();
            sum += e[s];
        }
        let o = &mut samples[base + i];
        o.sdf = h[HEAD_SDF];
        for s in 0..N_CLASSES {
            o.semantics[s] = e[s] / sum;
        }
        for a in 0..3 {
            let sig = 1.0 / (1.0 + (-h[HEAD_RGB + a]).exp());
            o.rgb[a] = sig * 1.002 - 0.001;
            o.deformation[a] = deformation_scale * tanh_stable(h[HEAD_DEFORMATION + a]);
        }
        o.pad = 0.0;
    }
}

/// Entry point `weights_main`: `raw` (`[n, 21]`, net_weight output of cubes `cubes[base..base + n]`) ->
/// `out[base + i] = 0.1 * raw[i]`, zero where the cube id is not below `n_cubes`.
pub fn weights(
    raw: &[f32],
    cubes: &[u32],
    base: usize,
    n_cubes: u32,
    out: &mut [[f32; N_CUBE_WEIGHTS]],
) {
    let n = raw.len() / N_CUBE_WEIGHTS;
    for row in 0..n {
        for j in 0..N_CUBE_WEIGHTS {
            out[base + row][j] = if cubes[base + row] < n_cubes {
                0.1 * raw[row * N_CUBE_WEIGHTS + j]
            } else {
                0.0
            };
        }
    }
}
