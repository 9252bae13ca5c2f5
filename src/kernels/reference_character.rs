//! Host side of `shaders/reference_character.wgsl`: the analytic reference character on the GPU (CPU
//! reference: [`super::cpu::reference_character`]; the field source is
//! [`crate::field::reference::ReferenceCharacter`]).

use crate::gpu::{BufferSlice, Recorder};
use crate::{check_params, kernel_def, Result};

/// Push constants of `reference_character.main`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ReferenceCharacterParams {
    /// Points of this dispatch.
    pub count: u32,
    /// Index of the first point in the bound buffer.
    pub base: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(
    reference_character::main,
    ReferenceCharacterParams {
        count,
        base,
        _p0,
        _p1
    }
);

/// Records the field samples of `count` points (`vec4<f32>` each, xyz used) from `points` into `samples`
/// ([`FieldSample`](crate::kernels::FieldSample) each).
pub fn record_points<'a>(
    rec: &mut Recorder<'a>,
    points: BufferSlice<'a>,
    samples: BufferSlice<'a>,
    count: u32,
) -> Result<()> {
    let p = ReferenceCharacterParams {
        count,
        ..Default::default()
    };
    rec.dispatch(
        &kernel_def!(reference_character::main),
        &[points, samples],
        &p,
        count as u64,
    )
}
