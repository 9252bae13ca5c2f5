//! 2-D convolution on the GPU (`shaders/templates/conv2d.wgsl`) as an implicit GEMM tiled like the matmul
//! kernel: the VAE's 3x3 and 1x1 convolutions, stride 1 and 2 with asymmetric padding (Downsample2D), bias
//! and a fused residual add, NCHW or channels-last input and output (so a 1x1 convolution also turns a
//! feature map into attention tokens and back). The geometry type is shared with the CPU reference.
//! The weight may be f32 or f16 ([`Tensor::dtype`]): variant `conv2d_f16` widens it to f32 on load.

use crate::gpu::{DType, Recorder, Tensor};
use crate::{check_params, kernel_def, Error, Result};

pub use crate::kernels::cpu::conv2d::Conv2dShape;

/// Output channels and output pixels computed by one workgroup.
pub const TILE: u64 = 64;

/// Adds `bias[co]`.
pub const FLAG_BIAS: u32 = 1;
/// Adds the residual (laid out like the output).
pub const FLAG_RESIDUAL: u32 = 2;
/// The input is channels-last `[n, h*w, cin]`.
pub const FLAG_IN_NHWC: u32 = 4;
/// The output (and residual) are channels-last `[n, oh*ow, cout]`.
pub const FLAG_OUT_NHWC: u32 = 8;

/// Push constants of `conv2d.wgsl` (both variants).
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Conv2dParams {
    /// Images.
    pub n: u32,
    /// Input channels.
    pub cin: u32,
    /// Input height.
    pub h: u32,
    /// Input width.
    pub w: u32,
    /// Output channels.
    pub cout: u32,
    /// Output height.
    pub oh: u32,
    /// Output width.
    pub ow: u32,
    /// Kernel height.
    pub kh: u32,
    /// Kernel width.
    pub kw: u32,
    /// Stride.
    pub stride: u32,
    /// Zero rows above the input.
    pub pad_top: u32,
    /// Zero columns left of the input.
    pub pad_left: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
    /// Padding.
    pub _p2: u32,
}
check_params!(
    [conv2d::main, conv2d_f16::main],
    Conv2dParams {
        n,
        cin,
        h,
        w,
        cout,
        oh,
        ow,
        kh,
        kw,
        stride,
        pad_top,
        pad_left,
        flags,
        _p0,
        _p1,
        _p2
    }
);

const _: () = {
    use crate::gpu::shaders::{conv2d as k, conv2d_f16 as k16};
    assert!(k::consts::BM as u64 == TILE && k::consts::BN as u64 == TILE);
    assert!(k::main::WORKGROUP_SIZE[0] == 16 && k::main::WORKGROUP_SIZE[1] == 16);
    assert!(k16::consts::BM as u64 == TILE && k16::consts::BN as u64 == TILE);
    assert!(k16::main::WORKGROUP_SIZE[0] == 16 && k16::main::WORKGROUP_SIZE[1] == 16);
};

/// Records `out = conv2d(x, weight) + bias (+ residual)` (PyTorch `Conv2d`, cross-correlation) for the
/// geometry `s`: `x` holds `n*cin*h*w` values (NCHW, or `[n, h*w, cin]` with `s.in_nhwc`), `weight` is
/// `[cout, cin, kh, kw]`, `bias` `[cout]`, `out` and `residual` hold `n*cout*oh*ow` values (NCHW, or
/// `[n, oh*ow, cout]` with `s.out_nhwc`). `weight` may be f16 ([`Tensor::from_slice_f16`]); the other
/// operands are f32. Every disagreement is an error naming the shapes.
pub fn conv2d<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    weight: &'a Tensor,
    bias: Option<&'a Tensor>,
    residual: Option<&'a Tensor>,
    s: &Conv2dShape,
    out: &'a Tensor,
) -> Result<()> {
    let bad = |what: &str| {
        Error::internal(format!(
            "conv2d {s:?}: {what} (x {:?}, weight {:?}, bias {:?}, residual {:?}, out {:?})",
            x.shape,
            weight.shape,
            bias.map(|b| &b.shape),
            residual.map(|r| &r.shape),
            out.shape
        ))
    };
    let Some((oh, ow)) = s.out_size() else {
        return Err(bad(
            "the kernel is larger than the padded input, or the stride is 0",
        ));
    };
    if x.numel() != s.n * s.cin * s.h * s.w {
        return Err(bad("x does not hold n*cin*h*w values"));
    }
    if weight.shape != [s.cout, s.cin, s.kh, s.kw] {
        return Err(bad("weight is not [cout, cin, kh, kw]"));
    }
    let n_out = s.n * s.cout * oh * ow;
    if out.numel() != n_out {
        return Err(bad("out does not hold n*cout*oh*ow values"));
    }
    for (what, t) in [
        ("x", Some(x)),
        ("bias", bias),
        ("residual", residual),
        ("out", Some(out)),
    ] {
        if t.is_some_and(|t| t.dtype() != DType::F32) {
            return Err(bad(&format!(
                "{what} is not f32; only the weight may be f16"
            )));
        }
    }
    if bias.is_some_and(|b| b.numel() != s.cout) {
        return Err(bad("bias is not [cout]"));
    }
    if residual.is_some_and(|r| r.numel() != n_out) {
        return Err(bad("residual does not hold n*cout*oh*ow values"));
    }
    if n_out == 0 {
        return Ok(());
    }
    let to32 = |what: &str, v: usize| {
        u32::try_from(v)
            .map_err(|_| Error::OverBudget(format!("conv2d {s:?}: {what} = {v} exceeds u32")))
    };
    to32("input values", x.numel())?;
    to32("output values", n_out)?;
    to32("weight values", weight.numel())?;
    let mut flags = 0;
    if bias.is_some() {
        flags |= FLAG_BIAS;
    }
    if residual.is_some() {
        flags |= FLAG_RESIDUAL;
    }
    if s.in_nhwc {
        flags |= FLAG_IN_NHWC;
    }
    if s.out_nhwc {
        flags |= FLAG_OUT_NHWC;
    }
    let p = Conv2dParams {
        n: to32("n", s.n)?,
        cin: to32("cin", s.cin)?,
        h: to32("h", s.h)?,
        w: to32("w", s.w)?,
        cout: to32("cout", s.cout)?,
        oh: to32("oh", oh)?,
        ow: to32("ow", ow)?,
        kh: to32("kh", s.kh)?,
        kw: to32("kw", s.kw)?,
        stride: to32("stride", s.stride)?,
        pad_top: to32("pad top", s.pad[0])?,
        pad_left: to32("pad left", s.pad[2])?,
        flags,
        _p0: 0,
        _p1: 0,
        _p2: 0,
    };
    let max = rec.gpu().info().limits.max_compute_work_group_count;
    let gx = ((s.n * oh * ow) as u64).div_ceil(TILE);
    let gy = (s.cout as u64).div_ceil(TILE);
    if gx > max[0] as u64 || gy > max[1] as u64 {
        return Err(Error::OverBudget(format!(
            "conv2d {s:?} needs {gx}x{gy} workgroups; the device allows {max:?}"
        )));
    }
    // Absent optional operands bind x: it is read-only and always a valid binding.
    let b = bias.unwrap_or(x);
    let r = residual.unwrap_or(x);
    let def = match weight.dtype() {
        DType::F32 => kernel_def!(conv2d::main),
        DType::F16 => kernel_def!(conv2d_f16::main),
    };
    rec.dispatch_groups(
        &def,
        &[
            x.buf.all(),
            weight.buf.all(),
            b.buf.all(),
            r.buf.all(),
            out.buf.all(),
        ],
        &p,
        [gx as u32, gy as u32, 1],
    )?;
    rec.count_flops(2 * n_out as u64 * (s.cin * s.kh * s.kw) as u64);
    Ok(())
}
