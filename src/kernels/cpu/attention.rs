//! CPU reference of `shaders/attention.wgsl`: multi-head scaled dot-product attention,
//! `softmax(q kᵀ / sqrt(head_dim)) v` per (batch, head), reading q/k/v as strided column slices.
//! Scores, softmax and the weighted sum are in f64, so GPU errors are measured against the true value.
//! [`AttnShape::mask`] adds the causal mask of CLIP's text encoder (query i sees keys 0..=i).

/// Shapes and layout of one attention call. q of batch b, token i, head h, dim d is at
/// `(b*lq + i)*q_stride + h*head_dim + d`; k and v likewise with `lk` and `kv_stride`. The caller passes
/// slices that start at the q/k/v column (so a packed `[L, 3E]` projection works with stride 3E).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttnShape {
    /// Independent sequences (e.g. views).
    pub batch: usize,
    /// Heads; head h reads columns `h*head_dim..(h+1)*head_dim`.
    pub heads: usize,
    /// Query tokens per sequence.
    pub lq: usize,
    /// Key/value tokens per sequence.
    pub lk: usize,
    /// Channels per head.
    pub head_dim: usize,
    /// Elements between consecutive query rows.
    pub q_stride: usize,
    /// Elements between consecutive key (and value) rows.
    pub kv_stride: usize,
    /// Which keys each query may attend to.
    pub mask: AttnMask,
}

/// Which keys a query may attend to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AttnMask {
    /// Every key (self- and cross-attention of the vision models and UNets).
    #[default]
    None,
    /// Key j is masked for query i when `j > i` (CLIP's text encoder). Query i always sees key 0, so no
    /// row is empty.
    Causal,
}

impl AttnMask {
    /// The push-constant word the kernels read (`causal`: 0 or 1).
    pub fn flag(self) -> u32 {
        match self {
            AttnMask::None => 0,
            AttnMask::Causal => 1,
        }
    }

    /// Whether key `j` is masked for query `i`.
    pub fn masks(self, i: usize, j: usize) -> bool {
        self == AttnMask::Causal && j > i
    }
}

/// Attention output, contiguous `[batch, lq, heads*head_dim]`. Keys masked by `s.mask` get probability
/// exactly 0, as the kernels' `NEG` score gives.
pub fn attention(q: &[f32], k: &[f32], v: &[f32], s: &AttnShape) -> Vec<f32> {
    let mask = s.mask;
    let e = s.heads * s.head_dim;
    let scale = 1.0 / (s.head_dim as f64).sqrt();
    let mut out = vec![0.0f32; s.batch * s.lq * e];
    let mut scores = vec![0.0f64; s.lk];
    let mut acc = vec![0.0f64; s.head_dim];
    for b in 0..s.batch {
        for h in 0..s.heads {
            for i in 0..s.lq {
                let qo = (b * s.lq + i) * s.q_stride + h * s.head_dim;
                let qr = &q[qo..qo + s.head_dim];
                // Max subtraction keeps exp() in range, exactly as the kernel's running max does.
                let mut max = f64::NEG_INFINITY;
                for (j, sc) in scores.iter_mut().enumerate() {
                    let ko = (b * s.lk + j) * s.kv_stride + h * s.head_dim;
                    let kr = &k[ko..ko + s.head_dim];
                    let dot: f64 = qr.iter().zip(kr).map(|(&a, &b)| a as f64 * b as f64).sum();
                    // exp(-inf - max) is exactly 0; key 0 is never masked, so max stays finite.
                    *sc = if mask.masks(i, j) {
                        f64::NEG_INFINITY
                    } else {
                        dot * scale
                    };
                    max = max.max(*sc);
                }
                let mut sum = 0.0f64;
                acc.iter_mut().for_each(|a| *a = 0.0);
                for (j, &sc) in scores.iter().enumerate() {
                    let p = (sc - max).exp();
                    sum += p;
                    let vo = (b * s.lk + j) * s.kv_stride + h * s.head_dim;
                    for (a, &vv) in acc.iter_mut().zip(&v[vo..vo + s.head_dim]) {
                        *a += p * vv as f64;
                    }
                }
                let oo = (b * s.lq + i) * e + h * s.head_dim;
                for (o, a) in out[oo..oo + s.head_dim].iter_mut().zip(&acc) {
                    *o = (a / sum) as f32;
                }
            }
        }
    }
    out
}
