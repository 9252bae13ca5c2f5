//! CPU reference of `shaders/strided_copy.wgsl`: a strided copy of a 4-D block whose innermost axis is
//! contiguous on both sides.

/// Where a 4-D block `extent` is read and written: element `(i0, i1, i2, i3)` moves from
/// `src_off + i0*s0 + i1*s1 + i2*s2 + i3` to `dst_off + i0*t0 + i1*t1 + i2*t2 + i3`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CopyLayout {
    /// Extents, outermost first; axis 3 is contiguous.
    pub extent: [usize; 4],
    /// Source strides of axes 0..3.
    pub src_stride: [usize; 3],
    /// Source element offset.
    pub src_off: usize,
    /// Destination strides of axes 0..3.
    pub dst_stride: [usize; 3],
    /// Destination element offset.
    pub dst_off: usize,
}

impl CopyLayout {
    /// Swaps axes 1 and 2 of a contiguous `[a, b, c, d]` tensor into a contiguous `[a, c, b, d]` one.
    pub fn swap_middle(a: usize, b: usize, c: usize, d: usize) -> CopyLayout {
        CopyLayout {
            extent: [a, b, c, d],
            src_stride: [b * c * d, c * d, d],
            src_off: 0,
            dst_stride: [b * c * d, d, b * d],
            dst_off: 0,
        }
    }

    /// Copies a contiguous `[rows, width]` source into columns `at..at+width` of a `[rows, total]`
    /// destination (concatenation along the last axis of a row-major tensor).
    pub fn into_columns(rows: usize, width: usize, total: usize, at: usize) -> CopyLayout {
        CopyLayout {
            extent: [1, 1, rows, width],
            src_stride: [0, 0, width],
            src_off: 0,
            dst_stride: [0, 0, total],
            dst_off: at,
        }
    }

    /// Values copied.
    pub fn count(&self) -> usize {
        self.extent.iter().product()
    }

    fn span(&self, stride: &[usize; 3], off: usize) -> usize {
        if self.count() == 0 {
            return 0;
        }
        let e = &self.extent;
        off + (e[0] - 1) * stride[0] + (e[1] - 1) * stride[1] + (e[2] - 1) * stride[2] + e[3]
    }

    /// One past the last source element read.
    pub fn src_span(&self) -> usize {
        self.span(&self.src_stride, self.src_off)
    }

    /// One past the last destination element written.
    pub fn dst_span(&self) -> usize {
        self.span(&self.dst_stride, self.dst_off)
    }
}

/// Applies `l`, reading `x` and writing into `out` (which keeps its other values). Both must hold the
/// spans `l` addresses.
pub fn strided_copy(x: &[f32], out: &mut [f32], l: &CopyLayout) {
    let [e0, e1, e2, e3] = l.extent;
    let (s, t) = (l.src_stride, l.dst_stride);
    for i0 in 0..e0 {
        for i1 in 0..e1 {
            for i2 in 0..e2 {
                let src = l.src_off + i0 * s[0] + i1 * s[1] + i2 * s[2];
                let dst = l.dst_off + i0 * t[0] + i1 * t[1] + i2 * t[2];
                out[dst..dst + e3].copy_from_slice(&x[src..src + e3]);
            }
        }
    }
}
