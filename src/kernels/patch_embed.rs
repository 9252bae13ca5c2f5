//! ViT patch embedding on the GPU (`shaders/patch_embed.wgsl`): Conv2d(3, d, p, stride p) straight to
//! row-major tokens, without an im2col buffer.

use crate::gpu::Recorder;
use crate::gpu::Tensor;
use crate::{check_params, kernel_def, Error, Result};

/// Tokens per workgroup (the kernel's patch cache holds 4 patches of at most 3*16*16 values).
const TOKENS_PER_GROUP: u64 = 4;
/// Largest patch size the kernel's workgroup memory holds.
pub const MAX_PATCH: usize = 16;

/// Push constants of `patch_embed.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PatchEmbedParams {
    /// Tokens over all images.
    pub total: u32,
    /// Tokens per image.
    pub tokens: u32,
    /// Patch columns per image.
    pub gw: u32,
    /// Image height.
    pub h: u32,
    /// Image width.
    pub w: u32,
    /// Patch size (= stride).
    pub p: u32,
    /// Output channels.
    pub d: u32,
    /// Padding.
    pub _p0: u32,
}
check_params!(
    patch_embed::main,
    PatchEmbedParams {
        total,
        tokens,
        gw,
        h,
        w,
        p,
        d,
        _p0
    }
);

/// Records the patch embedding: `img [n, 3, h, w]`, `weight [d, 3, p, p]`, `bias [d]` ->
/// `out [n, (h/p)*(w/p), d]` (tokens row-major over the patch grid; partial border patches dropped).
pub fn patch_embed<'a>(
    rec: &mut Recorder<'a>,
    img: &'a Tensor,
    weight: &'a Tensor,
    bias: &'a Tensor,
    out: &'a Tensor,
) -> Result<()> {
    let bad = || {
        Error::internal(format!(
            "patch_embed: shapes img {:?}, weight {:?}, bias {:?}, out {:?} do not agree \
             (want [n,3,h,w], [d,3,p,p] with p <= {MAX_PATCH}, [d], [n,(h/p)*(w/p),d])",
            img.shape, weight.shape, bias.shape, out.shape
        ))
    };
    let (&[n, 3, h, w], &[d, 3, p, p2]) = (img.shape.as_slice(), weight.shape.as_slice()) else {
        return Err(bad());
    };
    if p != p2 || p == 0 || p > MAX_PATCH || bias.numel() != d || h < p || w < p {
        return Err(bad());
    }
    let (gh, gw) = (h / p, w / p);
    if out.shape != [n, gh * gw, d] {
        return Err(bad());
    }
    let total = n * gh * gw;
    let to32 = |v: usize| {
        u32::try_from(v).map_err(|_| Error::OverBudget(format!("patch_embed: {v} exceeds u32")))
    };
    to32(img.numel())?;
    to32(out.numel())?;
    let params = PatchEmbedParams {
        total: to32(total)?,
        tokens: to32(gh * gw)?,
        gw: to32(gw)?,
        h: to32(h)?,
        w: to32(w)?,
        p: to32(p)?,
        d: to32(d)?,
        _p0: 0,
    };
    let max = rec.gpu().info().limits.max_compute_work_group_count;
    let groups = super::groups_for(total as u64, TOKENS_PER_GROUP, max)?;
    rec.dispatch_groups(
        &kernel_def!(patch_embed::main),
        &[
            img.buf.all(),
            weight.buf.all(),
            bias.buf.all(),
            out.buf.all(),
        ],
        &params,
        groups,
    )
}
