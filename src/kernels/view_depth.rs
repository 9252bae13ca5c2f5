//! Host side of `shaders/view_depth.wgsl`: triangles (model frame) rasterised into a pinhole view's depth
//! buffer with atomicMin on the depth's bits (CPU reference: [`super::cpu::view_depth`]; the camera is
//! [`crate::field::render::PinholeCamera`], which converts itself with `depth_params`).

use crate::gpu::{Buffer, Recorder};
use crate::{check_params, kernel_def, Error, Result};

/// The depth buffer's value where no triangle covers a pixel: the bits of +inf.
pub const EMPTY: u32 = 0x7f80_0000;

/// Push constants of `view_depth.main`: the camera (model frame; unit, orthogonal axes), the image size and
/// the triangle range.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ViewDepthParams {
    /// Camera centre.
    pub pos_x: f32,
    /// Camera centre.
    pub pos_y: f32,
    /// Camera centre.
    pub pos_z: f32,
    /// Image right.
    pub right_x: f32,
    /// Image right.
    pub right_y: f32,
    /// Image right.
    pub right_z: f32,
    /// Image down.
    pub down_x: f32,
    /// Image down.
    pub down_y: f32,
    /// Image down.
    pub down_z: f32,
    /// View direction.
    pub fwd_x: f32,
    /// View direction.
    pub fwd_y: f32,
    /// View direction.
    pub fwd_z: f32,
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// First triangle of this dispatch.
    pub base: u32,
    /// Triangles of this dispatch.
    pub count: u32,
    /// Triangles with a corner at camera z <= this are skipped.
    pub near: f32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
    /// Padding.
    pub _p2: u32,
}
check_params!(
    view_depth::main,
    ViewDepthParams {
        pos_x,
        pos_y,
        pos_z,
        right_x,
        right_y,
        right_z,
        down_x,
        down_y,
        down_z,
        fwd_x,
        fwd_y,
        fwd_z,
        fx,
        fy,
        cx,
        cy,
        width,
        height,
        base,
        count,
        near,
        _p0,
        _p1,
        _p2
    }
);

/// Records the rasterisation of triangles `params.base .. params.base + params.count` of `indices` (3 u32
/// each, into `verts`: one `vec4<f32>` per vertex, xyz the model-frame position, w its mesh's tag 0..7) into
/// `depth` (one u32 per pixel, filled with [`EMPTY`] before), which keeps the smallest ray distance per
/// pixel, its low 3 bits replaced by the tag (see [`super::cpu::view_depth::unpack`]).
pub fn record<'a>(
    rec: &mut Recorder<'a>,
    params: &ViewDepthParams,
    verts: &'a Buffer,
    indices: &'a Buffer,
    depth: &'a Buffer,
) -> Result<()> {
    let pixels = u64::from(params.width) * u64::from(params.height);
    if params.width == 0
        || params.height == 0
        || depth.size() < pixels * 4
        || indices.size() < (u64::from(params.base) + u64::from(params.count)) * 12
    {
        return Err(Error::internal(format!(
            "view_depth: triangles {}+{} or a {}x{} image do not fit '{}' ({} bytes) / '{}' ({} bytes)",
            params.base,
            params.count,
            params.width,
            params.height,
            indices.name(),
            indices.size(),
            depth.name(),
            depth.size()
        )));
    }
    if params.count == 0 {
        return Ok(());
    }
    rec.dispatch(
        &kernel_def!(view_depth::main),
        &[verts.all(), indices.all(), depth.all()],
        params,
        u64::from(params.count),
    )
}
