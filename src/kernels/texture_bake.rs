//! Host side of `shaders/texture_bake.wgsl`: UV-space rasterisation of a mesh (top-left rule) and the
//! per-texel resolve (CPU reference [`cpu::texture_bake`](super::cpu::texture_bake)).

use crate::gpu::{Buffer, Recorder};
use crate::{check_params, kernel_def, Error, Result};

/// Bytes per vertex in the `verts` buffer (position, normal, uv as 3 vec4).
pub const VERTEX_BYTES: u64 = 48;
/// Bytes per resolved texel (3 vec4).
pub const TEXEL_BYTES: u64 = 48;

/// Push constants of both entry points.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TextureBakeParams {
    /// Texture width in texels.
    pub width: u32,
    /// Texture height in texels.
    pub height: u32,
    /// First triangle (cover) or texel (resolve) of this dispatch.
    pub base: u32,
    /// Triangles (cover) or texels (resolve) of this dispatch.
    pub count: u32,
    /// Largest distance in texels from a gutter texel to its covered texel (resolve).
    pub gutter: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
    /// Padding.
    pub _p2: u32,
}
check_params!(
    [texture_bake::cover, texture_bake::resolve],
    TextureBakeParams {
        width,
        height,
        base,
        count,
        gutter,
        _p0,
        _p1,
        _p2
    }
);

/// Packs positions, normals and uvs into the kernel's `verts` layout (3 vec4 per vertex).
pub fn pack_vertices(
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    uvs: &[[f32; 2]],
) -> Vec<[f32; 4]> {
    let mut out = Vec::with_capacity(positions.len() * 3);
    for i in 0..positions.len() {
        let (p, n, t) = (positions[i], normals[i], uvs[i]);
        out.push([p[0], p[1], p[2], 0.0]);
        out.push([n[0], n[1], n[2], 0.0]);
        out.push([t[0], t[1], 0.0, 0.0]);
    }
    out
}

fn check_size(size: [u32; 2]) -> Result<()> {
    if size[0] == 0
        || size[1] == 0
        || u64::from(size[0]) * u64::from(size[1]) > u64::from(u32::MAX / 2)
    {
        return Err(Error::invalid(format!(
            "texture_bake: texture of {}x{} texels is empty or too large",
            size[0], size[1]
        )));
    }
    Ok(())
}

/// Records `cover` for triangles `base..base + count`: `ids` (one u32 per texel, filled with
/// [`cpu::texture_bake::NONE`](super::cpu::texture_bake::NONE) before) gets the smallest covering triangle id.
pub fn record_cover<'a>(
    rec: &mut Recorder<'a>,
    size: [u32; 2],
    verts: &'a Buffer,
    indices: &'a Buffer,
    ids: &'a Buffer,
    base: u32,
    count: u32,
) -> Result<()> {
    check_size(size)?;
    let texels = u64::from(size[0]) * u64::from(size[1]);
    if indices.size() < (u64::from(base) + u64::from(count)) * 12 || ids.size() < texels * 4 {
        return Err(Error::internal(format!(
            "texture_bake cover: {count} triangles from {base} or {texels} texels do not fit '{}' / '{}'",
            indices.name(),
            ids.name()
        )));
    }
    let p = TextureBakeParams {
        width: size[0],
        height: size[1],
        base,
        count,
        ..Default::default()
    };
    rec.dispatch(
        &kernel_def!(texture_bake::cover),
        &[verts.all(), indices.all(), ids.all()],
        &p,
        u64::from(count),
    )
}

/// Records `resolve` for texels `base..base + count` into `out` ([`TEXEL_BYTES`] per texel, texel
/// `base + i` at row i); `seeds` is jump_flood's result over `ids`.
#[allow(clippy::too_many_arguments)]
pub fn record_resolve<'a>(
    rec: &mut Recorder<'a>,
    size: [u32; 2],
    gutter: u32,
    verts: &'a Buffer,
    indices: &'a Buffer,
    ids: &'a Buffer,
    seeds: &'a Buffer,
    out: &'a Buffer,
    base: u32,
    count: u32,
) -> Result<()> {
    check_size(size)?;
    let texels = u64::from(size[0]) * u64::from(size[1]);
    if u64::from(base) + u64::from(count) > texels || out.size() < u64::from(count) * TEXEL_BYTES {
        return Err(Error::internal(format!(
            "texture_bake resolve: texels {base}+{count} of {texels} do not fit '{}' ({} bytes)",
            out.name(),
            out.size()
        )));
    }
    let p = TextureBakeParams {
        width: size[0],
        height: size[1],
        base,
        count,
        gutter,
        ..Default::default()
    };
    rec.dispatch(
        &kernel_def!(texture_bake::resolve),
        &[
            verts.all(),
            indices.all(),
            ids.all(),
            seeds.all(),
            out.all(),
        ],
        &p,
        u64::from(count),
    )
}
