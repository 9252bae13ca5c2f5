//! Fused multi-head attention on the GPU (`shaders/attention.wgsl`): `softmax(q kᵀ / sqrt(dh)) v` with an
//! online softmax over key tiles, so memory stays O(tokens) at any sequence length. q, k and v are read as
//! strided column slices (a packed `[L, 3E]` projection is bound once, three times, at element offsets).
//! [`AttnShape::mask`] selects the causal mask of CLIP's text encoder, or none.

use crate::gpu::Tensor;
use crate::gpu::{Buffer, Recorder};
use crate::kernels::cpu::attention::AttnShape;
use crate::kernels::KernelFamily;
use crate::{check_params, kernel_def, Error, Result};

use crate::kernels::variants::ATTENTION_BROADCAST;

/// Query rows per workgroup (one per thread).
pub const QUERY_TILE: u64 = 64;
/// Queries per workgroup of the broadcast kernel (`attention_broadcast`: [`ATTENTION_BROADCAST`], 64 threads
/// with 4 queries each).
pub const BROADCAST_QUERY_TILE: u64 = ATTENTION_BROADCAST.queries() as u64;
/// Largest head_dim: the tiled kernel cuts the head into [`DIM_CHUNK`]-column chunks (one workgroup per
/// chunk of output columns, scores summed over all chunks); 512 covers the full-size VAE's single-head mid
/// block and every UNet head (64..160).
pub const MAX_HEAD_DIM: usize = 512;
/// Columns of one head-dim chunk of the tiled kernel (`D` in `shaders/attention.wgsl`).
pub const DIM_CHUNK: usize = 64;
/// Largest head_dim of the broadcast kernel, which holds a whole head in named registers; wider heads run on
/// the tiled kernel.
pub const BROADCAST_MAX_HEAD_DIM: usize = 64;

/// Push constants of `attention.main`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AttentionParams {
    /// Query tokens per sequence.
    pub lq: u32,
    /// Key tokens per sequence.
    pub lk: u32,
    /// Channels per head.
    pub head_dim: u32,
    /// Elements between query rows.
    pub q_stride: u32,
    /// Elements between key/value rows.
    pub kv_stride: u32,
    /// Elements between output rows.
    pub o_stride: u32,
    /// Element offset of q(0, 0, 0, 0).
    pub q_off: u32,
    /// Element offset of k(0, 0, 0, 0).
    pub k_off: u32,
    /// Element offset of v(0, 0, 0, 0).
    pub v_off: u32,
    /// Element offset of out(0, 0, 0, 0).
    pub o_off: u32,
    /// Score scale, `1/sqrt(head_dim)`.
    pub scale: f32,
    /// 1: causal mask (key j > query i gets no weight), 0: none ([`AttnMask::flag`](crate::kernels::cpu::attention::AttnMask::flag)).
    pub causal: u32,
}
check_params!(
    [attention::main, attention_broadcast::main],
    AttentionParams {
        lq,
        lk,
        head_dim,
        q_stride,
        kv_stride,
        o_stride,
        q_off,
        k_off,
        v_off,
        o_off,
        scale,
        causal
    }
);

// The query tiles above size the dispatch: check them against the kernels build.rs compiled (the broadcast
// one expanded from src/kernels/variants.rs).
const _: () = {
    use crate::gpu::shaders::{attention as tiled, attention_broadcast as broadcast};
    assert!(
        tiled::main::WORKGROUP_SIZE[0] as u64 == QUERY_TILE
            && tiled::consts::BQ as u64 == QUERY_TILE
            && tiled::consts::D as usize == DIM_CHUNK
    );
    assert!(broadcast::main::WORKGROUP_SIZE[0] == ATTENTION_BROADCAST.threads);
    assert!(broadcast::consts::BQ as u64 == BROADCAST_QUERY_TILE);
};

/// Element offsets of q, k, v and the output inside their buffers, and the output's row stride
/// (`heads*head_dim` for the contiguous `[batch, lq, E]` output of the CPU reference).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttnOffsets {
    /// Offset of q(0, 0, 0, 0).
    pub q_off: usize,
    /// Offset of k(0, 0, 0, 0).
    pub k_off: usize,
    /// Offset of v(0, 0, 0, 0).
    pub v_off: usize,
    /// Offset of out(0, 0, 0, 0).
    pub o_off: usize,
    /// Elements between output rows.
    pub o_stride: usize,
}

fn u32_of(what: &str, v: usize) -> Result<u32> {
    u32::try_from(v).map_err(|_| Error::OverBudget(format!("attention: {what} = {v} exceeds u32")))
}

/// Elements needed by `rows` rows of stride `stride` whose used part ends `width` in: `off + (rows-1)*stride + width`.
fn span(rows: usize, width: usize, stride: usize, off: usize) -> usize {
    if rows == 0 {
        0
    } else {
        off + (rows - 1) * stride + width
    }
}

/// Records attention over raw buffers (q, k, v may be the same buffer). Checks head_dim, strides and every
/// operand's extent, returning `Error::internal` naming the shape.
pub fn record_attention_strided<'a>(
    rec: &mut Recorder<'a>,
    q: &'a Buffer,
    k: &'a Buffer,
    v: &'a Buffer,
    out: &'a Buffer,
    s: &AttnShape,
    o: &AttnOffsets,
) -> Result<()> {
    let mut family = KernelFamily::for_device(rec.gpu());
    if family == KernelFamily::Broadcast && !broadcast_fits(s, o) {
        family = KernelFamily::Tiled;
    }
    record_attention_kernel(rec, family, q, k, v, out, s, o)
}

/// Whether the broadcast kernel (vec4 loads of q, k, v) can address this call: head_dim at most
/// [`BROADCAST_MAX_HEAD_DIM`], head_dim, the input strides and offsets multiples of 4 (the output is stored
/// per element, so its layout is free).
pub fn broadcast_fits(s: &AttnShape, o: &AttnOffsets) -> bool {
    s.head_dim <= BROADCAST_MAX_HEAD_DIM
        && [
            s.head_dim,
            s.q_stride,
            s.kv_stride,
            o.q_off,
            o.k_off,
            o.v_off,
        ]
        .iter()
        .all(|v| v % 4 == 0)
}

/// [`record_attention_strided`] with an explicit kernel family (tests and benchmarks compare them); both
/// families apply `s.mask` the same way.
#[allow(clippy::too_many_arguments)]
pub fn record_attention_kernel<'a>(
    rec: &mut Recorder<'a>,
    family: KernelFamily,
    q: &'a Buffer,
    k: &'a Buffer,
    v: &'a Buffer,
    out: &'a Buffer,
    s: &AttnShape,
    o: &AttnOffsets,
) -> Result<()> {
    let bad = |what: &str| Error::internal(format!("attention {s:?} {o:?}: {what}"));
    let e = s.heads * s.head_dim;
    if s.head_dim == 0 || s.head_dim > MAX_HEAD_DIM {
        return Err(bad(&format!("head_dim must be in 1..={MAX_HEAD_DIM}")));
    }
    if s.lk == 0 && s.lq > 0 {
        return Err(bad("no keys to attend to"));
    }
    if s.q_stride < e || s.kv_stride < e || o.o_stride < e {
        return Err(bad("row stride smaller than heads*head_dim"));
    }
    let fits = |b: &Buffer, elems: usize| (elems as u64) * 4 <= b.size();
    let checks = [
        ("q", q, span(s.batch * s.lq, e, s.q_stride, o.q_off)),
        ("k", k, span(s.batch * s.lk, e, s.kv_stride, o.k_off)),
        ("v", v, span(s.batch * s.lk, e, s.kv_stride, o.v_off)),
        ("out", out, span(s.batch * s.lq, e, o.o_stride, o.o_off)),
    ];
    for (what, b, need) in checks {
        if !fits(b, need) {
            return Err(bad(&format!(
                "{what} buffer '{}' of {} bytes is smaller than the {need} elements addressed",
                b.name(),
                b.size()
            )));
        }
    }
    if s.batch == 0 || s.heads == 0 || s.lq == 0 {
        return Ok(());
    }
    let p = AttentionParams {
        lq: u32_of("lq", s.lq)?,
        lk: u32_of("lk", s.lk)?,
        head_dim: u32_of("head_dim", s.head_dim)?,
        q_stride: u32_of("q_stride", s.q_stride)?,
        kv_stride: u32_of("kv_stride", s.kv_stride)?,
        o_stride: u32_of("o_stride", o.o_stride)?,
        q_off: u32_of("q_off", o.q_off)?,
        k_off: u32_of("k_off", o.k_off)?,
        v_off: u32_of("v_off", o.v_off)?,
        o_off: u32_of("o_off", o.o_off)?,
        scale: 1.0 / (s.head_dim as f32).sqrt(),
        causal: s.mask.flag(),
    };
    // Element indices are u32 in the kernel: the largest must fit (it does for every buffer < 16 GiB).
    for (what, _, need) in checks {
        u32_of(what, need)?;
    }
    let max = rec.gpu().info().limits.max_compute_work_group_count;
    let tile = match family {
        KernelFamily::Tiled => QUERY_TILE,
        KernelFamily::Broadcast => BROADCAST_QUERY_TILE,
    };
    let chunks = match family {
        KernelFamily::Tiled => s.head_dim.div_ceil(DIM_CHUNK) as u64,
        KernelFamily::Broadcast => 1,
    };
    let groups = [
        (s.lq as u64).div_ceil(tile),
        s.heads as u64 * chunks,
        s.batch as u64,
    ];
    if groups.iter().zip(max).any(|(&g, m)| g > m as u64) {
        return Err(Error::OverBudget(format!(
            "attention {s:?} needs {groups:?} workgroups; the device allows {max:?}"
        )));
    }
    let def = match family {
        KernelFamily::Tiled => kernel_def!(attention::main),
        KernelFamily::Broadcast => {
            if !family.available(rec.gpu()) || !broadcast_fits(s, o) {
                return Err(bad(
                    "the broadcast kernel needs subgroups of 8+ lanes, head_dim <= 64 and head_dim, input strides and offsets multiples of 4",
                ));
            }
            kernel_def!(attention_broadcast::main)
        }
    };
    rec.dispatch_groups(
        &def,
        &[q.all(), k.all(), v.all(), out.all()],
        &p,
        [groups[0] as u32, groups[1] as u32, groups[2] as u32],
    )?;
    // The two matrix products; exp and the softmax bookkeeping are not counted.
    let per_head = 4 * (s.lq as u64) * (s.lk as u64) * (s.head_dim as u64);
    rec.count_flops(per_head * (s.heads as u64) * (s.batch as u64));
    Ok(())
}

/// Records `out = attention(q, k, v)` with q, k, v read from tensors at element offsets `q_off`, `k_off`,
/// `v_off` and strides from `s` (pass the same packed tensor three times for a fused q|k|v projection);
/// `out` is contiguous `[batch, lq, heads*head_dim]` (any shape with that many elements).
#[allow(clippy::too_many_arguments)]
pub fn record_attention<'a>(
    rec: &mut Recorder<'a>,
    q: &'a Tensor,
    k: &'a Tensor,
    v: &'a Tensor,
    s: &AttnShape,
    q_off: usize,
    k_off: usize,
    v_off: usize,
    out: &'a Tensor,
) -> Result<()> {
    let e = s.heads * s.head_dim;
    if out.numel() != s.batch * s.lq * e {
        return Err(Error::internal(format!(
            "attention {s:?}: out {:?} is not [{}, {}, {e}]",
            out.shape, s.batch, s.lq
        )));
    }
    let o = AttnOffsets {
        q_off,
        k_off,
        v_off,
        o_off: 0,
        o_stride: e,
    };
    record_attention_strided(rec, &q.buf, &k.buf, &v.buf, &out.buf, s, &o)
}
