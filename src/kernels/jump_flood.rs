//! Host side of `shaders/jump_flood.wgsl`: jump flooding from seed texels (CPU reference
//! [`cpu::jump_flood`](super::cpu::jump_flood), which also gives the step schedule).

use crate::gpu::{Buffer, Recorder};
use crate::{check_params, kernel_def, Error, Result};

/// Push constants of both entry points.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct JumpFloodParams {
    /// Grid width in texels.
    pub width: u32,
    /// Grid height in texels.
    pub height: u32,
    /// Offset of this step (step).
    pub step: u32,
    /// Padding.
    pub _p0: u32,
}
check_params!(
    [jump_flood::init, jump_flood::step],
    JumpFloodParams {
        width,
        height,
        step,
        _p0
    }
);

/// Records the whole flood: `init` from `src` (NONE = not a seed) into `a`, then every step of
/// [`cpu::jump_flood::steps`](super::cpu::jump_flood::steps)`(reach)` ping-ponging between `a` and `b`.
/// Returns the buffer that holds the result.
pub fn record_flood<'a>(
    rec: &mut Recorder<'a>,
    size: [u32; 2],
    reach: u32,
    src: &'a Buffer,
    a: &'a Buffer,
    b: &'a Buffer,
) -> Result<&'a Buffer> {
    let texels = u64::from(size[0]) * u64::from(size[1]);
    if texels == 0 || texels > u64::from(u32::MAX / 2) {
        return Err(Error::invalid(format!(
            "jump_flood: grid of {}x{} texels is empty or too large",
            size[0], size[1]
        )));
    }
    for buf in [src, a, b] {
        if buf.size() < texels * 4 {
            return Err(Error::internal(format!(
                "jump_flood: '{}' ({} bytes) holds fewer than {texels} texels",
                buf.name(),
                buf.size()
            )));
        }
    }
    let mut p = JumpFloodParams {
        width: size[0],
        height: size[1],
        ..Default::default()
    };
    rec.dispatch(
        &kernel_def!(jump_flood::init),
        &[src.all(), a.all()],
        &p,
        texels,
    )?;
    let (mut from, mut to) = (a, b);
    for k in super::cpu::jump_flood::steps(reach) {
        p.step = k;
        rec.dispatch(
            &kernel_def!(jump_flood::step),
            &[from.all(), to.all()],
            &p,
            texels,
        )?;
        std::mem::swap(&mut from, &mut to);
    }
    Ok(from)
}
