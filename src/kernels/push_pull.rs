//! Host side of `shaders/push_pull.wgsl`: push-pull hole filling of an RGBA8 image through its mip pyramid
//! (CPU reference [`cpu::push_pull`](super::cpu::push_pull), which also gives the level sizes).

use crate::gpu::{Buffer, Recorder};
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of both entry points.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PushPullParams {
    /// First texel of the level read.
    pub src_offset: u32,
    /// Its width.
    pub src_width: u32,
    /// Its height.
    pub src_height: u32,
    /// First texel of the level written.
    pub dst_offset: u32,
    /// Its width.
    pub dst_width: u32,
    /// Its height.
    pub dst_height: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(
    [push_pull::pull, push_pull::push],
    PushPullParams {
        src_offset,
        src_width,
        src_height,
        dst_offset,
        dst_width,
        dst_height,
        _p0,
        _p1
    }
);

/// Texels of the whole pyramid of a `size` image (the size of the `levels` buffer, in u32).
pub fn pyramid_texels(size: [u32; 2]) -> u64 {
    super::cpu::push_pull::level_sizes(size)
        .iter()
        .map(|s| u64::from(s[0]) * u64::from(s[1]))
        .sum()
}

/// Records the fill of the image at the start of `levels` (level 0, `size` texels, packed RGBA8, alpha 0 =
/// empty): every pull, then every push; level 0 then holds the filled image.
pub fn record_fill<'a>(rec: &mut Recorder<'a>, size: [u32; 2], levels: &'a Buffer) -> Result<()> {
    let total = pyramid_texels(size);
    if size.contains(&0) || total > u64::from(u32::MAX) || levels.size() < total * 4 {
        return Err(Error::internal(format!(
            "push_pull: a {}x{} pyramid ({total} texels) does not fit '{}' ({} bytes)",
            size[0],
            size[1],
            levels.name(),
            levels.size()
        )));
    }
    let sizes = super::cpu::push_pull::level_sizes(size);
    let mut offsets = vec![0u32];
    for s in &sizes {
        let last = *offsets.last().unwrap_or(&0);
        offsets.push(last + s[0] * s[1]);
    }
    let params = |fine: usize, pull: bool| {
        let (s, d) = if pull {
            (fine, fine + 1)
        } else {
            (fine + 1, fine)
        };
        PushPullParams {
            src_offset: offsets[s],
            src_width: sizes[s][0],
            src_height: sizes[s][1],
            dst_offset: offsets[d],
            dst_width: sizes[d][0],
            dst_height: sizes[d][1],
            ..Default::default()
        }
    };
    for l in 0..sizes.len() - 1 {
        let p = params(l, true);
        let n = u64::from(p.dst_width) * u64::from(p.dst_height);
        rec.dispatch(&kernel_def!(push_pull::pull), &[levels.all()], &p, n)?;
    }
    for l in (0..sizes.len() - 1).rev() {
        let p = params(l, false);
        let n = u64::from(p.dst_width) * u64::from(p.dst_height);
        rec.dispatch(&kernel_def!(push_pull::push), &[levels.all()], &p, n)?;
    }
    Ok(())
}
