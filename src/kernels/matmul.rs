//! `y = act(x · Wᵀ + b) (+ r)` on the GPU (`shaders/templates/matmul.wgsl`), W in PyTorch Linear layout
//! `[out, in]`: every linear layer of the encoder and the transformer. Bias, activation and a residual add
//! are epilogue flags, so `x += proj(h)` and `act(fc(h))` are one dispatch each.
//!
//! W may be stored as f32 or f16 ([`Buffer::dtype`]); each kernel has a variant per weight type (`*_f16`,
//! expanded from the same template), which widens the weights to f32 on load, so sums stay f32 either way.

use crate::gpu::Tensor;
use crate::gpu::{Buffer, DType, KernelDef, Recorder};
use crate::kernels::{Act, KernelFamily};
use crate::{check_params, kernel_def, Error, Result};

use crate::kernels::variants::{
    MatmulBroadcast, MATMUL_BROADCAST, MATMUL_BROADCAST_F16, MATMUL_BROADCAST_NARROW,
    MATMUL_BROADCAST_NARROW_F16,
};

/// Rows and columns of y computed by one workgroup.
pub const TILE: u64 = 64;

/// Push constants of `matmul.main`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MatmulParams {
    /// Rows of x and y.
    pub m: u32,
    /// Columns of y (rows of W).
    pub n: u32,
    /// Inner dimension (columns of W).
    pub k: u32,
    /// Elements between rows of x.
    pub ldx: u32,
    /// Element offset of x(0, 0).
    pub x_off: u32,
    /// Elements between rows of y.
    pub ldy: u32,
    /// Element offset of y(0, 0).
    pub y_off: u32,
    /// Elements between rows of the residual.
    pub ldr: u32,
    /// Element offset of r(0, 0).
    pub r_off: u32,
    /// [`FLAG_BIAS`] | [`FLAG_RESIDUAL`] | [`FLAG_ACCUMULATE`].
    pub flags: u32,
    /// [`Act`] as u32.
    pub act: u32,
    /// Padding.
    pub _p0: u32,
}
check_params!(
    [
        matmul::main,
        matmul_f16::main,
        matmul_broadcast::main,
        matmul_broadcast_narrow::main,
        matmul_broadcast_f16::main,
        matmul_broadcast_narrow_f16::main
    ],
    MatmulParams {
        m,
        n,
        k,
        ldx,
        x_off,
        ldy,
        y_off,
        ldr,
        r_off,
        flags,
        act,
        _p0
    }
);

/// Adds `bias[col]` before the activation.
pub const FLAG_BIAS: u32 = 1;
/// Adds `r(row, col)` after the activation.
pub const FLAG_RESIDUAL: u32 = 2;
/// Adds the previous `y(row, col)` after the activation (in-place residual: no second binding of y).
pub const FLAG_ACCUMULATE: u32 = 4;

/// Where a matmul reads and writes inside its buffers, for column slices of wider tensors.
/// `x(i, kk) = x[x_off + i*ldx + kk]`, `y(i, j) = y[y_off + i*ldy + j]`, `r(i, j) = r[r_off + i*ldr + j]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatmulLayout {
    /// Rows.
    pub m: usize,
    /// Inner dimension.
    pub k: usize,
    /// Output columns.
    pub n: usize,
    /// Row stride of x (elements).
    pub ldx: usize,
    /// Element offset of x.
    pub x_off: usize,
    /// Row stride of y (elements).
    pub ldy: usize,
    /// Element offset of y.
    pub y_off: usize,
    /// Row stride of the residual (elements).
    pub ldr: usize,
    /// Element offset of the residual.
    pub r_off: usize,
}

impl MatmulLayout {
    /// Contiguous `x[m, k]`, `y[m, n]`, `r[m, n]`.
    pub fn dense(m: usize, k: usize, n: usize) -> MatmulLayout {
        MatmulLayout {
            m,
            k,
            n,
            ldx: k,
            x_off: 0,
            ldy: n,
            y_off: 0,
            ldr: n,
            r_off: 0,
        }
    }
}

/// What the residual epilogue adds.
#[derive(Debug, Clone, Copy)]
pub enum Residual<'a> {
    /// Nothing.
    None,
    /// A separate buffer laid out by `ldr`/`r_off`.
    Buffer(&'a Buffer),
    /// The output's previous contents (`y += ...`).
    InPlace,
}

fn u32_of(what: &str, v: usize) -> Result<u32> {
    u32::try_from(v).map_err(|_| Error::OverBudget(format!("matmul: {what} = {v} exceeds u32")))
}

/// Elements a strided operand must hold: last element `off + (rows-1)*ld + cols - 1`.
fn span(rows: usize, cols: usize, ld: usize, off: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        off + (rows - 1) * ld + cols
    }
}

// `entry` sizes its dispatch from these constants; check that the kernels build.rs compiled (the broadcast ones
// expanded from src/kernels/variants.rs) really have those tiles.
const _: () = {
    const fn check(v: MatmulBroadcast, workgroup: [u32; 3], rows: u32, cols: u32) {
        assert!(workgroup[0] == v.threads && workgroup[1] == 1 && workgroup[2] == 1);
        assert!(rows == v.rows && cols == v.cols());
    }
    use crate::gpu::shaders::{self, matmul_broadcast as wide, matmul_broadcast_narrow as narrow};
    use crate::gpu::shaders::{
        matmul_broadcast_f16 as wide16, matmul_broadcast_narrow_f16 as narrow16,
    };
    check(
        MATMUL_BROADCAST,
        wide::main::WORKGROUP_SIZE,
        wide::consts::ROWS,
        wide::consts::COLS,
    );
    check(
        MATMUL_BROADCAST_NARROW,
        narrow::main::WORKGROUP_SIZE,
        narrow::consts::ROWS,
        narrow::consts::COLS,
    );
    check(
        MATMUL_BROADCAST_F16,
        wide16::main::WORKGROUP_SIZE,
        wide16::consts::ROWS,
        wide16::consts::COLS,
    );
    check(
        MATMUL_BROADCAST_NARROW_F16,
        narrow16::main::WORKGROUP_SIZE,
        narrow16::consts::ROWS,
        narrow16::consts::COLS,
    );
    // The f16 variants share the f32 ones' tiles, so `entry` picks the width before the weight type.
    assert!(
        MATMUL_BROADCAST_F16.rows == MATMUL_BROADCAST.rows
            && MATMUL_BROADCAST_F16.threads == MATMUL_BROADCAST.threads
            && MATMUL_BROADCAST_NARROW_F16.rows == MATMUL_BROADCAST_NARROW.rows
            && MATMUL_BROADCAST_NARROW_F16.threads == MATMUL_BROADCAST_NARROW.threads
    );
    assert!(
        shaders::matmul::consts::BM as u64 == TILE && shaders::matmul::consts::BN as u64 == TILE
    );
    assert!(
        shaders::matmul_f16::consts::BM as u64 == TILE
            && shaders::matmul_f16::consts::BN as u64 == TILE
    );
};

/// From this many columns on, the wide broadcast tile leaves at most a quarter of its columns idle; below
/// (the decoder's 64-wide layers) the narrow one runs.
const BROADCAST_WIDE_MIN_N: usize = 3 * MATMUL_BROADCAST.cols() as usize / 4;

/// The entry point for `n` output columns and weights stored as `w`, and the rows and columns of y one of
/// its workgroups computes. The broadcast kernel comes in two widths: [`MATMUL_BROADCAST`] (64x256 tiles
/// from 64 threads) and, below [`BROADCAST_WIDE_MIN_N`] (192) columns, [`MATMUL_BROADCAST_NARROW`] (64x64
/// tiles from 16 threads); both give each thread 4 columns of 64 rows. Every kernel has an f16-weight twin.
fn entry(family: KernelFamily, n: usize, w: DType) -> (KernelDef, u64, u64) {
    let tile = |v: MatmulBroadcast| (v.rows as u64, v.cols() as u64);
    let wide = n >= BROADCAST_WIDE_MIN_N;
    match (family, w) {
        (KernelFamily::Tiled, DType::F32) => (kernel_def!(matmul::main), TILE, TILE),
        (KernelFamily::Tiled, DType::F16) => (kernel_def!(matmul_f16::main), TILE, TILE),
        (KernelFamily::Broadcast, DType::F32) if wide => {
            let (tm, tn) = tile(MATMUL_BROADCAST);
            (kernel_def!(matmul_broadcast::main), tm, tn)
        }
        (KernelFamily::Broadcast, DType::F16) if wide => {
            let (tm, tn) = tile(MATMUL_BROADCAST_F16);
            (kernel_def!(matmul_broadcast_f16::main), tm, tn)
        }
        (KernelFamily::Broadcast, DType::F32) => {
            let (tm, tn) = tile(MATMUL_BROADCAST_NARROW);
            (kernel_def!(matmul_broadcast_narrow::main), tm, tn)
        }
        (KernelFamily::Broadcast, DType::F16) => {
            let (tm, tn) = tile(MATMUL_BROADCAST_NARROW_F16);
            (kernel_def!(matmul_broadcast_narrow_f16::main), tm, tn)
        }
    }
}

/// Records a matmul over raw buffers with an explicit layout. `w` is `[n, k]` contiguous from the start of
/// its buffer, f32 or f16 as [`Buffer::dtype`] says, `bias` `[n]`; x, y and the residual are f32.
/// Checks every operand's extent and element type against its buffer and returns `Error::internal` naming
/// the layout.
/// Runs the device's [`KernelFamily::for_device`].
#[allow(clippy::too_many_arguments)]
pub fn record_matmul_strided<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Buffer,
    w: &'a Buffer,
    bias: Option<&'a Buffer>,
    residual: Residual<'a>,
    act: Act,
    out: &'a Buffer,
    l: &MatmulLayout,
) -> Result<()> {
    let kernel = KernelFamily::for_device(rec.gpu());
    record_matmul_kernel(rec, kernel, x, w, bias, residual, act, out, l)
}

/// [`record_matmul_strided`] with an explicit kernel (tests and benchmarks compare the two).
#[allow(clippy::too_many_arguments)]
pub fn record_matmul_kernel<'a>(
    rec: &mut Recorder<'a>,
    kernel: KernelFamily,
    x: &'a Buffer,
    w: &'a Buffer,
    bias: Option<&'a Buffer>,
    residual: Residual<'a>,
    act: Act,
    out: &'a Buffer,
    l: &MatmulLayout,
) -> Result<()> {
    if !kernel.available(rec.gpu()) {
        return Err(Error::internal(format!(
            "matmul kernel {kernel:?} needs subgroups of at least 8 lanes with ballot operations"
        )));
    }
    let bad = |what: &str| Error::internal(format!("matmul {l:?}: {what}"));
    if l.ldx < l.k || l.ldy < l.n {
        return Err(bad("row stride smaller than the row"));
    }
    let fits = |b: &Buffer, elems: usize| b.dtype().bytes(elems) <= b.size();
    for (what, b) in [("x", Some(x)), ("y", Some(out)), ("bias", bias)] {
        if let Some(b) = b.filter(|b| b.dtype() != DType::F32) {
            return Err(bad(&format!(
                "{what} buffer '{}' holds {:?} values; only w may be f16",
                b.name(),
                b.dtype()
            )));
        }
    }
    if !fits(x, span(l.m, l.k, l.ldx, l.x_off)) {
        return Err(bad(&format!(
            "x buffer '{}' of {} bytes is too small",
            x.name(),
            x.size()
        )));
    }
    if !fits(w, l.n * l.k) {
        return Err(bad(&format!(
            "w buffer '{}' of {} bytes is too small",
            w.name(),
            w.size()
        )));
    }
    if !fits(out, span(l.m, l.n, l.ldy, l.y_off)) {
        return Err(bad(&format!(
            "y buffer '{}' of {} bytes is too small",
            out.name(),
            out.size()
        )));
    }
    let mut flags = 0;
    if let Some(b) = bias {
        if !fits(b, l.n) {
            return Err(bad(&format!(
                "bias buffer '{}' of {} bytes is too small",
                b.name(),
                b.size()
            )));
        }
        flags |= FLAG_BIAS;
    }
    // Absent optional operands bind x: it is read-only and always large enough to be a valid binding.
    let res_buf = match residual {
        Residual::None => x,
        Residual::InPlace => {
            flags |= FLAG_ACCUMULATE;
            x
        }
        Residual::Buffer(r) => {
            if r.dtype() != DType::F32 {
                return Err(bad(&format!(
                    "residual buffer '{}' holds {:?} values; only w may be f16",
                    r.name(),
                    r.dtype()
                )));
            }
            if l.ldr < l.n || !fits(r, span(l.m, l.n, l.ldr, l.r_off)) {
                return Err(bad(&format!(
                    "residual buffer '{}' of {} bytes does not fit",
                    r.name(),
                    r.size()
                )));
            }
            flags |= FLAG_RESIDUAL;
            r
        }
    };
    if l.m == 0 || l.n == 0 {
        return Ok(());
    }
    let p = MatmulParams {
        m: u32_of("m", l.m)?,
        n: u32_of("n", l.n)?,
        k: u32_of("k", l.k)?,
        ldx: u32_of("ldx", l.ldx)?,
        x_off: u32_of("x_off", l.x_off)?,
        ldy: u32_of("ldy", l.ldy)?,
        y_off: u32_of("y_off", l.y_off)?,
        ldr: u32_of("ldr", l.ldr)?,
        r_off: u32_of("r_off", l.r_off)?,
        flags,
        act: act as u32,
        _p0: 0,
    };
    // y columns on x, y rows on y: both stay far below the 65535 limit for every layer of the model.
    let max = rec.gpu().info().limits.max_compute_work_group_count;
    let (def, tm, tn) = entry(kernel, l.n, w.dtype());
    let gx = (l.n as u64).div_ceil(tn);
    let gy = (l.m as u64).div_ceil(tm);
    if gx > max[0] as u64 || gy > max[1] as u64 {
        return Err(Error::OverBudget(format!(
            "matmul {l:?} needs {gx}x{gy} workgroups; the device allows {max:?}"
        )));
    }
    let b = bias.unwrap_or(x);
    rec.dispatch_groups(
        &def,
        &[x.all(), w.all(), b.all(), res_buf.all(), out.all()],
        &p,
        [gx as u32, gy as u32, 1],
    )?;
    rec.count_flops(2 * (l.m as u64) * (l.n as u64) * (l.k as u64));
    Ok(())
}

/// Records `out = act(x · wᵀ + bias) (+ residual)`. x is `[.., k]` (leading dimensions flattened into m rows),
/// w `[n, k]`, bias `[n]`, residual and out `[.., n]` with m rows. Passing `out` itself as `residual`
/// adds to the previous contents of `out` (`x += proj(h)` without a second binding).
pub fn record_matmul<'a>(
    rec: &mut Recorder<'a>,
    x: &'a Tensor,
    w: &'a Tensor,
    bias: Option<&'a Tensor>,
    residual: Option<&'a Tensor>,
    act: Act,
    out: &'a Tensor,
) -> Result<()> {
    let shapes = || {
        format!(
            "x {:?}, w {:?}, bias {:?}, residual {:?}, out {:?}",
            x.shape,
            w.shape,
            bias.map(|b| &b.shape),
            residual.map(|r| &r.shape),
            out.shape
        )
    };
    let bad = |why: &str| Error::internal(format!("matmul: {why}: {}", shapes()));
    let (&k, xlead) = x
        .shape
        .split_last()
        .ok_or_else(|| bad("x has no dimensions"))?;
    if w.shape.len() != 2 || w.shape[1] != k {
        return Err(bad("w must be [n, k]"));
    }
    let n = w.shape[0];
    let m: usize = xlead.iter().product();
    let (&on, olead) = out
        .shape
        .split_last()
        .ok_or_else(|| bad("out has no dimensions"))?;
    if on != n || olead.iter().product::<usize>() != m {
        return Err(bad("out must be [m, n]"));
    }
    if let Some(b) = bias {
        if b.shape != [n] {
            return Err(bad("bias must be [n]"));
        }
    }
    let res = match residual {
        None => Residual::None,
        Some(r) if std::ptr::eq(r, out) => Residual::InPlace,
        Some(r) => {
            if r.shape != out.shape {
                return Err(bad("residual must have out's shape"));
            }
            Residual::Buffer(&r.buf)
        }
    };
    record_matmul_strided(
        rec,
        &x.buf,
        &w.buf,
        bias.map(|b| &b.buf),
        res,
        act,
        &out.buf,
        &MatmulLayout::dense(m, k, n),
    )
}
