//! Host side of each WGSL kernel: parameter structs (checked against naga's reflection) and recording
//! helpers. The CPU reference of each kernel lives in [`cpu`] under the same name.
//!
//! The vocabulary the kernels share sits here too: the field sample layout every sampling kernel writes,
//! the semantic classes, activations, and the kernel family.

pub mod add;
pub mod attention;
pub mod brick_samples;
pub mod conv2d;
pub mod conv_transpose;
pub mod cpu;
pub mod ddim_step;
pub mod decoder_out;
pub mod field_points;
pub mod flexicubes;
pub mod geglu;
pub mod grid_field;
pub mod group_norm;
pub mod jump_flood;
pub mod lattice;
pub mod layer_sdf;
pub mod layernorm;
pub mod matmul;
pub mod patch_embed;
pub mod pos_resize;
pub mod proposal;
pub mod push_pull;
pub mod reference_character;
pub mod scan;
pub mod strided_copy;
pub mod texture_bake;
pub mod timestep_embedding;
pub mod triplane_sample;
pub mod unary;
pub mod upsample_nearest;
pub mod variants;
pub mod view_depth;
pub mod view_render;

/// Number of semantic classes.
pub const N_CLASSES: usize = 4;
/// Class index of hair.
pub const CLASS_HAIR: usize = 0;
/// Class index of face skin.
pub const CLASS_FACE: usize = 1;
/// Class index of body skin.
pub const CLASS_BODY: usize = 2;
/// Class index of cloth.
pub const CLASS_CLOTH: usize = 3;
/// FlexiCubes weights per cube: 12 beta (edges), 8 alpha (corners), 1 gamma.
pub const N_CUBE_WEIGHTS: usize = 21;

/// One field sample, laid out exactly as the GPU kernels write it (12 floats, 48 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FieldSample {
    /// Signed distance, negative inside.
    pub sdf: f32,
    /// Softmax class probabilities (hair, face skin, body skin, cloth).
    pub semantics: [f32; N_CLASSES],
    /// Colour (not clamped).
    pub rgb: [f32; 3],
    /// Offset added to the grid vertex before extraction (model frame).
    pub deformation: [f32; 3],
    /// Padding to 48 bytes.
    pub pad: f32,
}

// Every kernel that reads or writes samples declares `struct Sample` with this exact layout.
const _: () = {
    use crate::gpu::shaders;
    let n = std::mem::size_of::<FieldSample>();
    assert!(shaders::reference_character::structs::Sample == n);
    assert!(shaders::grid_field::structs::Sample == n);
    assert!(shaders::proposal::structs::Sample == n);
    assert!(shaders::brick_samples::structs::Sample == n);
};

/// Which family of the matmul, conv2d and attention kernels runs. Both compute the same sums in the same
/// order per output; they differ in how they move data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelFamily {
    /// `matmul.wgsl`, `conv2d.wgsl`, `attention.wgsl`: tiles staged through workgroup memory, for GPUs.
    Tiled,
    /// `matmul_broadcast`, `matmul_broadcast_narrow`, `conv2d_broadcast`, `conv2d_broadcast_narrow`,
    /// `attention_broadcast` (expanded by build.rs from
    /// `shaders/templates/` with the parameters in [`variants`]): operands shared through `subgroupBroadcast`,
    /// for CPU Vulkan drivers (lavapipe, SwiftShader), where per-lane loads are scalar loops and workgroup
    /// memory buys nothing.
    Broadcast,
}

impl KernelFamily {
    /// The family for this device: [`KernelFamily::Broadcast`] on CPU devices whose compute subgroups have
    /// at least 8 lanes and ballot operations, otherwise [`KernelFamily::Tiled`].
    /// `STDGEN_KERNELS=tiled|broadcast` overrides it (broadcast only where the device can run it).
    pub fn for_device(gpu: &crate::gpu::Gpu) -> KernelFamily {
        static FORCED: std::sync::OnceLock<Option<KernelFamily>> = std::sync::OnceLock::new();
        let forced = *FORCED.get_or_init(|| match std::env::var("STDGEN_KERNELS").as_deref() {
            Ok("tiled") => Some(KernelFamily::Tiled),
            Ok("broadcast") => Some(KernelFamily::Broadcast),
            _ => None,
        });
        let can = KernelFamily::Broadcast.available(gpu);
        match forced {
            Some(KernelFamily::Broadcast) if can => KernelFamily::Broadcast,
            Some(_) => KernelFamily::Tiled,
            None if can && gpu.info().device_type == "cpu" => KernelFamily::Broadcast,
            None => KernelFamily::Tiled,
        }
    }

    /// Whether `gpu` can run this family.
    pub fn available(self, gpu: &crate::gpu::Gpu) -> bool {
        let l = &gpu.info().limits;
        self == KernelFamily::Tiled || (l.subgroup_broadcast && l.subgroup_size >= 8)
    }
}

/// Workgroup count for `n` items of `per_group` items each, as a 1-D or 2-D grid within `max` per dimension.
pub fn groups_for(n: u64, per_group: u64, max: [u32; 3]) -> crate::Result<[u32; 3]> {
    let groups = n.div_ceil(per_group).max(1);
    if groups <= max[0] as u64 {
        return Ok([groups as u32, 1, 1]);
    }
    let gx = max[0] as u64;
    let gy = groups.div_ceil(gx);
    if gy > max[1] as u64 {
        return Err(crate::Error::OverBudget(format!(
            "{n} items exceed the device's dispatch limits {max:?}"
        )));
    }
    Ok([gx as u32, gy as u32, 1])
}

/// Activation applied in a kernel's epilogue (values match the WGSL `act` parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u32)]
pub enum Act {
    /// Identity.
    #[default]
    None = 0,
    /// Exact (erf) GELU.
    Gelu = 1,
    /// SiLU (x * sigmoid(x)).
    Silu = 2,
    /// ReLU.
    Relu = 3,
    /// QuickGELU (`x * sigmoid(1.702 x)`, CLIP's `quick_gelu`).
    QuickGelu = 4,
}
