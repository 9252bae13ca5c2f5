//! 2-D convolution on the GPU as an implicit GEMM on the matmul kernels' schemes: the VAE's and UNet's 3x3
//! and 1x1 convolutions, stride 1 and 2 with asymmetric padding (Downsample2D), bias and a fused residual
//! add, NCHW or channels-last input and output (so a 1x1 convolution also turns a feature map into
//! attention tokens and back). The geometry type is shared with the CPU reference.
//!
//! Both kernel families ([`KernelFamily`]) exist, picked per device like matmul's:
//! [`KernelFamily::Tiled`] runs `shaders/templates/conv2d.wgsl` (64x64 tiles staged through workgroup memory,
//! like `matmul.wgsl`); [`KernelFamily::Broadcast`] runs `shaders/templates/conv2d_broadcast.wgsl` (the
//! scheme of `matmul_broadcast.wgsl`, rows = output pixels, columns = output channels) in two widths from
//! [`variants`](crate::kernels::variants): [`CONV2D_BROADCAST`] (128 pixels x 128 channels) from
//! [`BROADCAST_WIDE_MIN_COUT`] (96) output channels on, [`CONV2D_BROADCAST_NARROW`] (128 x 32) below.
//! Both compute every output as f32 sums in the same k order `(ci, ky, kx)`.
//! The weight may be f32 or f16 ([`Tensor::dtype`]): every kernel has an `_f16` variant that widens it to
//! f32 on load.

use crate::gpu::{DType, KernelDef, Recorder, Tensor};
use crate::kernels::variants::{
    MatmulBroadcast, CONV2D_BROADCAST, CONV2D_BROADCAST_F16, CONV2D_BROADCAST_NARROW,
    CONV2D_BROADCAST_NARROW_F16,
};
use crate::kernels::KernelFamily;
use crate::{check_params, kernel_def, Error, Result};

pub use crate::kernels::cpu::conv2d::Conv2dShape;

/// Output channels and output pixels computed by one workgroup of the tiled kernel.
pub const TILE: u64 = 64;

/// Adds `bias[co]`.
pub const FLAG_BIAS: u32 = 1;
/// Adds the residual (laid out like the output).
pub const FLAG_RESIDUAL: u32 = 2;
/// The input is channels-last `[n, h*w, cin]`.
pub const FLAG_IN_NHWC: u32 = 4;
/// The output (and residual) are channels-last `[n, oh*ow, cout]`.
pub const FLAG_OUT_NHWC: u32 = 8;

/// Push constants of `conv2d.wgsl` and `conv2d_broadcast.wgsl` (every variant).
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
    [
        conv2d::main,
        conv2d_f16::main,
        conv2d_broadcast::main,
        conv2d_broadcast_narrow::main,
        conv2d_broadcast_f16::main,
        conv2d_broadcast_narrow_f16::main
    ],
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

// `entry` sizes its dispatch from these constants; check that the kernels build.rs compiled (the broadcast ones
// expanded from src/kernels/variants.rs) really have those tiles.
const _: () = {
    use crate::gpu::shaders::{conv2d as k, conv2d_f16 as k16};
    assert!(k::consts::BM as u64 == TILE && k::consts::BN as u64 == TILE);
    assert!(k::main::WORKGROUP_SIZE[0] == 16 && k::main::WORKGROUP_SIZE[1] == 16);
    assert!(k16::consts::BM as u64 == TILE && k16::consts::BN as u64 == TILE);
    assert!(k16::main::WORKGROUP_SIZE[0] == 16 && k16::main::WORKGROUP_SIZE[1] == 16);
    const fn check(v: MatmulBroadcast, workgroup: [u32; 3], rows: u32, cols: u32) {
        assert!(workgroup[0] == v.threads && workgroup[1] == 1 && workgroup[2] == 1);
        assert!(rows == v.rows && cols == v.cols());
    }
    use crate::gpu::shaders::{conv2d_broadcast as wide, conv2d_broadcast_narrow as narrow};
    use crate::gpu::shaders::{
        conv2d_broadcast_f16 as wide16, conv2d_broadcast_narrow_f16 as narrow16,
    };
    check(
        CONV2D_BROADCAST,
        wide::main::WORKGROUP_SIZE,
        wide::consts::ROWS,
        wide::consts::COLS,
    );
    check(
        CONV2D_BROADCAST_NARROW,
        narrow::main::WORKGROUP_SIZE,
        narrow::consts::ROWS,
        narrow::consts::COLS,
    );
    check(
        CONV2D_BROADCAST_F16,
        wide16::main::WORKGROUP_SIZE,
        wide16::consts::ROWS,
        wide16::consts::COLS,
    );
    check(
        CONV2D_BROADCAST_NARROW_F16,
        narrow16::main::WORKGROUP_SIZE,
        narrow16::consts::ROWS,
        narrow16::consts::COLS,
    );
    // The f16 variants share the f32 ones' tiles, so `entry` picks the width before the weight type.
    assert!(
        CONV2D_BROADCAST_F16.rows == CONV2D_BROADCAST.rows
            && CONV2D_BROADCAST_F16.threads == CONV2D_BROADCAST.threads
            && CONV2D_BROADCAST_NARROW_F16.rows == CONV2D_BROADCAST_NARROW.rows
            && CONV2D_BROADCAST_NARROW_F16.threads == CONV2D_BROADCAST_NARROW.threads
    );
};

/// From this many output channels on, the wide broadcast tile leaves at most a quarter of its channels
/// idle; below (the tiny UNets' 32 and 64 channels, conv_out's 4) the narrow one runs.
pub const BROADCAST_WIDE_MIN_COUT: usize = 3 * CONV2D_BROADCAST.cols() as usize / 4;

/// The entry point for `cout` output channels and weights stored as `w`, and the output pixels and
/// channels one of its workgroups computes.
fn entry(family: KernelFamily, cout: usize, w: DType) -> (KernelDef, u64, u64) {
    let tile = |v: MatmulBroadcast| (v.rows as u64, v.cols() as u64);
    let wide = cout >= BROADCAST_WIDE_MIN_COUT;
    match (family, w) {
        (KernelFamily::Tiled, DType::F32) => (kernel_def!(conv2d::main), TILE, TILE),
        (KernelFamily::Tiled, DType::F16) => (kernel_def!(conv2d_f16::main), TILE, TILE),
        (KernelFamily::Broadcast, DType::F32) if wide => {
            let (tp, tc) = tile(CONV2D_BROADCAST);
            (kernel_def!(conv2d_broadcast::main), tp, tc)
        }
        (KernelFamily::Broadcast, DType::F16) if wide => {
            let (tp, tc) = tile(CONV2D_BROADCAST_F16);
            (kernel_def!(conv2d_broadcast_f16::main), tp, tc)
        }
        (KernelFamily::Broadcast, DType::F32) => {
            let (tp, tc) = tile(CONV2D_BROADCAST_NARROW);
            (kernel_def!(conv2d_broadcast_narrow::main), tp, tc)
        }
        (KernelFamily::Broadcast, DType::F16) => {
            let (tp, tc) = tile(CONV2D_BROADCAST_NARROW_F16);
            (kernel_def!(conv2d_broadcast_narrow_f16::main), tp, tc)
        }
    }
}

/// Records `out = conv2d(x, weight) + bias (+ residual)` (PyTorch `Conv2d`, cross-correlation) for the
/// geometry `s`: `x` holds `n*cin*h*w` values (NCHW, or `[n, h*w, cin]` with `s.in_nhwc`), `weight` is
/// `[cout, cin, kh, kw]`, `bias` `[cout]`, `out` and `residual` hold `n*cout*oh*ow` values (NCHW, or
/// `[n, oh*ow, cout]` with `s.out_nhwc`). `weight` may be f16 ([`Tensor::from_slice_f16`]); the other
/// operands are f32. Every disagreement is an error naming the shapes.
/// Runs the device's [`KernelFamily::for_device`].
pub fn conv2d<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    weight: &'a Tensor,
    bias: Option<&'a Tensor>,
    residual: Option<&'a Tensor>,
    s: &Conv2dShape,
    out: &'a Tensor,
) -> Result<()> {
    let family = KernelFamily::for_device(rec.gpu());
    conv2d_kernel(rec, family, x, weight, bias, residual, s, out)
}

/// [`conv2d`] with an explicit kernel family (tests and benchmarks compare the two); an error where the
/// device cannot run `family`.
#[allow(clippy::too_many_arguments)]
pub fn conv2d_kernel<'a>(
    rec: &mut Recorder<'a>,
    family: KernelFamily,
    x: &'a Tensor,
    weight: &'a Tensor,
    bias: Option<&'a Tensor>,
    residual: Option<&'a Tensor>,
    s: &Conv2dShape,
    out: &'a Tensor,
) -> Result<()> {
    if !family.available(rec.gpu()) {
        return Err(Error::internal(format!(
            "conv2d kernel {family:?} needs subgroups of at least 8 lanes with ballot operations"
        )));
    }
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
    let (def, tile_pixels, tile_channels) = entry(family, s.cout, weight.dtype());
    let pixels = (s.n * oh * ow) as u64;
    // The tiled kernel puts pixels on x and channels on y, the broadcast one (like matmul_broadcast: rows
    // of the GEMM on y) the other way round.
    let (gx, gy) = match family {
        KernelFamily::Tiled => (
            pixels.div_ceil(tile_pixels),
            (s.cout as u64).div_ceil(tile_channels),
        ),
        KernelFamily::Broadcast => (
            (s.cout as u64).div_ceil(tile_channels),
            pixels.div_ceil(tile_pixels),
        ),
    };
    if gx > max[0] as u64 || gy > max[1] as u64 {
        return Err(Error::OverBudget(format!(
            "conv2d {s:?} needs {gx}x{gy} workgroups; the device allows {max:?}"
        )));
    }
    // Absent optional operands bind x: it is read-only and always a valid binding.
    let b = bias.unwrap_or(x);
    let r = residual.unwrap_or(x);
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
