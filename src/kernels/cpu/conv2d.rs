//! CPU reference of `shaders/templates/conv2d.wgsl` and `conv2d_broadcast.wgsl`: 2-D convolution (PyTorch
//! `Conv2d` semantics, cross-correlation) with any kernel size, one stride, asymmetric zero padding, optional
//! bias and residual, and NCHW or channels-last (`[n, h*w, c]` token) layouts. Sums in f64 in the kernels' k
//! order `(ci, ky, kx)`, so it is a reference to measure the GPU's f32 sums against. The `_f16` variants'
//! reference is this one on [`f16_rounded`](super::matmul::f16_rounded) weights.

/// Geometry and layouts of one convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Conv2dShape {
    /// Images.
    pub n: usize,
    /// Input channels.
    pub cin: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding `[top, bottom, left, right]` (diffusers' Downsample2D: `[0, 1, 0, 1]`).
    pub pad: [usize; 4],
    /// `x` is channels-last `[n, h*w, cin]` instead of NCHW.
    pub in_nhwc: bool,
    /// `out` (and the residual) are channels-last `[n, oh*ow, cout]` instead of NCHW.
    pub out_nhwc: bool,
}

impl Conv2dShape {
    /// NCHW in and out, square kernel `k`, symmetric padding `pad`.
    #[allow(clippy::too_many_arguments)]
    pub fn nchw(
        n: usize,
        cin: usize,
        h: usize,
        w: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> Conv2dShape {
        Conv2dShape {
            n,
            cin,
            h,
            w,
            cout,
            kh: k,
            kw: k,
            stride,
            pad: [pad; 4],
            in_nhwc: false,
            out_nhwc: false,
        }
    }

    /// Output `(height, width)`, or None where the padded input is smaller than the kernel or the stride
    /// is 0.
    pub fn out_size(&self) -> Option<(usize, usize)> {
        let ph = self.h + self.pad[0] + self.pad[1];
        let pw = self.w + self.pad[2] + self.pad[3];
        if self.stride == 0 || self.kh == 0 || self.kw == 0 || ph < self.kh || pw < self.kw {
            return None;
        }
        Some((
            (ph - self.kh) / self.stride + 1,
            (pw - self.kw) / self.stride + 1,
        ))
    }

    /// Index of input value (image, channel, y, x) in `x`.
    pub fn x_index(&self, b: usize, c: usize, y: usize, x: usize) -> usize {
        if self.in_nhwc {
            ((b * self.h + y) * self.w + x) * self.cin + c
        } else {
            ((b * self.cin + c) * self.h + y) * self.w + x
        }
    }

    /// Index of output value (image, channel, pixel `oy*ow + ox`) in `out`, for `ohw` output pixels.
    pub fn out_index(&self, b: usize, co: usize, pix: usize, ohw: usize) -> usize {
        if self.out_nhwc {
            (b * ohw + pix) * self.cout + co
        } else {
            (b * self.cout + co) * ohw + pix
        }
    }
}

/// `out = conv(x, weight) + bias (+ residual)`, `weight [cout, cin, kh, kw]`, `bias [cout]`, the residual
/// laid out like `out`. Panics on a shape that does not fit (a caller bug).
pub fn conv2d(
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    residual: Option<&[f32]>,
    s: &Conv2dShape,
) -> Vec<f32> {
    let (oh, ow) = s
        .out_size()
        .expect("conv2d: kernel larger than the padded input");
    let ohw = oh * ow;
    let kdim = s.cin * s.kh * s.kw;
    assert_eq!(x.len(), s.n * s.cin * s.h * s.w, "conv2d: x length");
    assert_eq!(weight.len(), s.cout * kdim, "conv2d: weight length");
    let mut out = vec![0.0f32; s.n * s.cout * ohw];
    for b in 0..s.n {
        for pix in 0..ohw {
            let (oy, ox) = (pix / ow, pix % ow);
            for co in 0..s.cout {
                let mut acc = 0.0f64;
                for k in 0..kdim {
                    let (ci, r) = (k / (s.kh * s.kw), k % (s.kh * s.kw));
                    let iy = oy * s.stride + r / s.kw;
                    let ix = ox * s.stride + r % s.kw;
                    if iy < s.pad[0]
                        || iy - s.pad[0] >= s.h
                        || ix < s.pad[2]
                        || ix - s.pad[2] >= s.w
                    {
                        continue;
                    }
                    let xv = x[s.x_index(b, ci, iy - s.pad[0], ix - s.pad[2])];
                    acc += weight[co * kdim + k] as f64 * xv as f64;
                }
                if let Some(bb) = bias {
                    acc += bb[co] as f64;
                }
                let o = s.out_index(b, co, pix, ohw);
                if let Some(r) = residual {
                    acc += r[o] as f64;
                }
                out[o] = acc as f32;
            }
        }
    }
    out
}
