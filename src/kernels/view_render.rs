//! Host side of `shaders/view_render.wgsl`: the analytic reference character rendered through a pinhole
//! camera on the GPU, by sphere tracing (CPU reference: [`super::cpu::view_render`]; the camera is
//! [`crate::field::render::PinholeCamera`], which converts itself with `view_params`).

use crate::gpu::{Buffer, Recorder};
use crate::{check_params, kernel_def, Error, Result};

/// Bytes per output pixel (one `vec4<u32>`: RGBA8, class, depth bits, steps).
pub const PIXEL_BYTES: u64 = 16;

/// Push constants of `view_render.main`: the camera (model frame; unit axes), the pixel range and the trace
/// settings.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ViewRenderParams {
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
    /// Pixels of this dispatch.
    pub count: u32,
    /// First pixel of this dispatch.
    pub base: u32,
    /// Step budget per ray.
    pub max_steps: u32,
    /// A ray hits where the SDF falls below this.
    pub hit_eps: f32,
    /// Largest ray distance before a miss.
    pub max_depth: f32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(
    view_render::main,
    ViewRenderParams {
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
        count,
        base,
        max_steps,
        hit_eps,
        max_depth,
        _p0,
        _p1
    }
);

/// Records the render of pixels `params.base .. params.base + params.count` of a `params.width` x `height`
/// image into `pixels` ([`PIXEL_BYTES`] each, at the pixel's own index).
pub fn record<'a>(
    rec: &mut Recorder<'a>,
    params: &ViewRenderParams,
    height: u32,
    pixels: &'a Buffer,
) -> Result<()> {
    let total = u64::from(params.width) * u64::from(height);
    if params.width == 0
        || height == 0
        || u64::from(params.base) + u64::from(params.count) > total
        || pixels.size() < total * PIXEL_BYTES
    {
        return Err(Error::internal(format!(
            "view_render: pixels {}+{} of a {}x{height} image do not fit '{}' ({} bytes)",
            params.base,
            params.count,
            params.width,
            pixels.name(),
            pixels.size()
        )));
    }
    rec.dispatch(
        &kernel_def!(view_render::main),
        &[pixels.all()],
        params,
        u64::from(params.count),
    )
}
