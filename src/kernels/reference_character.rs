//! Host side of `shaders/reference_character.wgsl`: the analytic reference character on the GPU
//! (its CPU reference is [`crate::field::reference::ReferenceCharacter`]).

use crate::field::GridSpec;
use crate::field::DeviceField;
use crate::gpu::{Buffer, BufferSlice, Recorder};
use crate::{check_params, kernel_def, Result};

/// Push constants of `reference_character.main`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ReferenceParams {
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
    ReferenceParams {
        count,
        base,
        _p0,
        _p1
    }
);

/// The reference character bound to a device (no resources: its parameters are WGSL constants).
pub struct DeviceReference;

impl DeviceField for DeviceReference {
    fn record_points<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        points: BufferSlice<'a>,
        samples: BufferSlice<'a>,
        count: u32,
    ) -> Result<()> {
        let p = ReferenceParams {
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

    fn record_cube_weights<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        _grid: &GridSpec,
        _cubes: BufferSlice<'a>,
        weights: &'a Buffer,
        _count: u32,
    ) -> Result<()> {
        // No learned weights: zeros normalise to the unit weights of plain dual marching cubes.
        rec.fill(weights, 0);
        Ok(())
    }
}
