//! Compute pipelines made from the SPIR-V that build.rs generates, cached per kernel entry point.

use super::conv::VkResultExt;
use super::debug::DebugNames;
use super::instance::DeviceLimits;
use crate::{Error, Result};
use ash::vk;

/// What build.rs knows about one kernel entry point (see the generated `shaders` module).
#[derive(Debug, Clone, Copy)]
pub struct KernelDef {
    /// `<file>.<entry>`: the pipeline's debug name and cache key.
    pub name: &'static str,
    /// Entry point name.
    pub entry: &'static str,
    /// SPIR-V words as little-endian bytes.
    pub spirv: &'static [u8],
    /// Storage bindings the entry point uses: (binding, read-only).
    pub bindings: &'static [(u32, bool)],
    /// Bytes of the push-constant block (0 = none).
    pub params_size: usize,
    /// Workgroup size.
    pub workgroup_size: [u32; 3],
}

/// Builds a [`KernelDef`] from a generated entry-point module: `kernel_def!(reference_character::main)`.
#[macro_export]
macro_rules! kernel_def {
    ($file:ident :: $ep:ident) => {
        $crate::gpu::KernelDef {
            name: $crate::gpu::shaders::$file::$ep::NAME,
            entry: $crate::gpu::shaders::$file::$ep::ENTRY,
            spirv: $crate::gpu::shaders::$file::$ep::SPIRV,
            bindings: $crate::gpu::shaders::$file::$ep::BINDINGS,
            params_size: $crate::gpu::shaders::$file::$ep::PARAMS_SIZE,
            workgroup_size: $crate::gpu::shaders::$file::$ep::WORKGROUP_SIZE,
        }
    };
}

/// Checks at compile time that a `#[repr(C)]` parameter struct matches the WGSL `var<immediate>` struct
/// that naga reflected: same size and the same offset for every listed field.
/// `check_params!(reference_character::main, RefParams { count, base });`
#[macro_export]
macro_rules! check_params {
    // Several entry points sharing one parameter struct: `check_params!([a::main, b::main], P { .. })`.
    ([$($file:ident :: $ep:ident),+ $(,)?], $ty:ident $fields:tt) => {
        $($crate::check_params!($file::$ep, $ty $fields);)+
    };
    ($file:ident :: $ep:ident, $ty:ty { $($field:ident),* $(,)? }) => {
        const _: () = {
            assert!(::core::mem::size_of::<$ty>() == $crate::gpu::shaders::$file::$ep::PARAMS_SIZE,
                "parameter struct size differs from the WGSL struct");
            $(assert!(::core::mem::offset_of!($ty, $field) == $crate::gpu::shaders::$file::$ep::params::$field,
                concat!("parameter field `", stringify!($field), "` has a different offset in WGSL"));)*
        };
    };
}

/// A created compute pipeline.
pub struct Pipeline {
    pub(crate) def: KernelDef,
    pub(crate) module: vk::ShaderModule,
    pub(crate) set_layout: vk::DescriptorSetLayout,
    pub(crate) layout: vk::PipelineLayout,
    pub(crate) raw: vk::Pipeline,
}

impl Pipeline {
    /// # Safety
    /// No submission using the pipeline may be in flight.
    pub(crate) unsafe fn destroy(&self, dev: &ash::Device) {
        // The caller guarantees no submission uses the pipeline; the objects belong to `dev`.
        // SAFETY: see above.
        unsafe { dev.destroy_pipeline(self.raw, None) };
        // SAFETY: see above; the pipeline that used the layout is gone.
        unsafe { dev.destroy_pipeline_layout(self.layout, None) };
        // SAFETY: see above; the layout that used it is gone.
        unsafe { dev.destroy_descriptor_set_layout(self.set_layout, None) };
        // SAFETY: see above.
        unsafe { dev.destroy_shader_module(self.module, None) };
    }
}

impl Pipeline {
    /// Creates the compute pipeline of `def` on `dev`, checking the device's limits first.
    pub(crate) fn create(
        dev: &ash::Device,
        names: &DebugNames,
        limits: &DeviceLimits,
        def: &KernelDef,
    ) -> Result<Pipeline> {
        let wg: u32 = def.workgroup_size.iter().product();
        if wg > limits.max_compute_work_group_invocations {
            return Err(Error::NoDevice(format!(
                "kernel {} needs {wg} invocations per workgroup; the device allows {}",
                def.name, limits.max_compute_work_group_invocations
            )));
        }
        if def.params_size as u32 > limits.max_push_constants_size {
            return Err(Error::NoDevice(format!(
                "kernel {} needs {} push-constant bytes; the device allows {}",
                def.name, def.params_size, limits.max_push_constants_size
            )));
        }
        if def.spirv.len() % 4 != 0 {
            return Err(Error::internal(format!(
                "kernel {}: SPIR-V length not a multiple of 4",
                def.name
            )));
        }
        let words: Vec<u32> = def
            .spirv
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let mut guard = Guard {
            dev,
            module: None,
            set_layout: None,
            layout: None,
        };
        // SAFETY: naga produced and validated the SPIR-V at build time; `guard` destroys the module if a
        // later step fails.
        let module = unsafe {
            dev.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
        }
        .vk("vkCreateShaderModule")?;
        guard.module = Some(module);
        names.set(module, def.name);
        let bindings: Vec<vk::DescriptorSetLayoutBinding> = def
            .bindings
            .iter()
            .map(|&(b, _)| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        // SAFETY: a valid create info whose bindings outlive the call; `guard` destroys the layout on failure.
        let set_layout = unsafe {
            dev.create_descriptor_set_layout(
                &vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings),
                None,
            )
        }
        .vk("vkCreateDescriptorSetLayout")?;
        guard.set_layout = Some(set_layout);
        names.set(set_layout, def.name);
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
            .offset(0)
            .size(def.params_size as u32)];
        let set_layouts = [set_layout];
        let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
        if def.params_size > 0 {
            layout_info = layout_info.push_constant_ranges(&ranges);
        }
        // SAFETY: the set layout was created above on this device; `guard` destroys the layout on failure.
        let layout = unsafe { dev.create_pipeline_layout(&layout_info, None) }
            .vk("vkCreatePipelineLayout")?;
        guard.layout = Some(layout);
        names.set(layout, def.name);
        let entry = std::ffi::CString::new(def.entry)
            .map_err(|_| Error::internal("entry point name with NUL"))?;
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(&entry);
        let info = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(layout)];
        // SAFETY: module and layout were created above on this device; the entry point exists in the module
        // (build.rs reflected it).
        let raw = unsafe { dev.create_compute_pipelines(vk::PipelineCache::null(), &info, None) }
            .map_err(|(_, e)| super::conv::map_err("vkCreateComputePipelines", e))?[0];
        names.set(raw, def.name);
        guard.module = None;
        guard.set_layout = None;
        guard.layout = None;
        Ok(Pipeline {
            def: *def,
            module,
            set_layout,
            layout,
            raw,
        })
    }
}

/// Destroys partially created pipeline objects when creation fails half-way.
struct Guard<'a> {
    dev: &'a ash::Device,
    module: Option<vk::ShaderModule>,
    set_layout: Option<vk::DescriptorSetLayout>,
    layout: Option<vk::PipelineLayout>,
}

impl Drop for Guard<'_> {
    fn drop(&mut self) {
        // These objects were created by this device and never used by a submission.
        if let Some(l) = self.layout {
            // SAFETY: see above.
            unsafe { self.dev.destroy_pipeline_layout(l, None) };
        }
        if let Some(s) = self.set_layout {
            // SAFETY: see above.
            unsafe { self.dev.destroy_descriptor_set_layout(s, None) };
        }
        if let Some(m) = self.module {
            // SAFETY: see above.
            unsafe { self.dev.destroy_shader_module(m, None) };
        }
    }
}
