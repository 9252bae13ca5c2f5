//! The S-LRM on the GPU: the camera-modulated ViT encoder ([`super::encoder`]), the triplane transformer
//! ([`super::transformer`]) and the field decoder ([`super::decoder`]), the graph of
//! [`CpuModel`](super::reference::CpuModel) op for op on the WGSL kernels.
//!
//! Weights are uploaded once by [`Model::load`] (LoRA merged at load, scale `1/r`, exactly as the CPU
//! reference merges them, so both graphs see bit-identical weights). [`Model::forward`] runs the stages in
//! order, one submission per embedding, ViT layer, transformer block and output head, and reports progress
//! between them.

use crate::error::{Error, Result};
use crate::field::TriplaneField;
use crate::gpu::{Budget, Gpu, Tensor};
use crate::nn::cameras::CAMERA_DIM;
use crate::nn::config::ModelConfig;
use crate::nn::decoder::DeviceDecoder;
pub use crate::nn::device::ForwardStats;
use crate::nn::device::Run;
use crate::nn::encoder::Encoder;
use crate::nn::load::{Branch, Decoder};
use crate::nn::reference::check_forward_inputs;
use crate::nn::trace::Trace;
use crate::nn::transformer::Transformer;
use crate::nn::weights::Weights;
use std::sync::Arc;

/// Triplanes on the device, `[3, C, R, R]` (plane 0 = (x, y), 1 = (x, z), 2 = (z, y)).
pub struct Planes {
    pub(crate) tensor: Tensor,
    channels: usize,
    res: usize,
}

impl Planes {
    /// Uploads host planes `[3, channels, res, res]` (e.g. the golden `planes`).
    pub fn from_host(gpu: &Gpu, data: &[f32], channels: usize, res: usize) -> Result<Planes> {
        let want = 3 * channels * res * res;
        if data.len() != want || channels == 0 || res == 0 {
            return Err(Error::invalid(format!(
                "planes: {} values, expected 3 x {channels} x {res} x {res} = {want}",
                data.len()
            )));
        }
        let budget = Budget::new(u64::MAX);
        Ok(Planes {
            tensor: Tensor::from_slice(gpu, &budget, "triplanes", &[3, channels, res, res], data)?,
            channels,
            res,
        })
    }

    /// Channels per plane.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Plane resolution.
    pub fn res(&self) -> usize {
        self.res
    }

    /// Copies the planes to the host, `[3, C, R, R]` row-major.
    pub fn download(&self) -> Result<Vec<f32>> {
        self.tensor.to_vec()
    }
}

/// The S-LRM with its weights on the device.
pub struct Model {
    gpu: Gpu,
    cfg: ModelConfig,
    encoder: Encoder,
    transformer: Transformer,
    decoder: Arc<DeviceDecoder>,
    weight_bytes: u64,
}

impl Model {
    /// Uploads every tensor of `weights` (layout checked against its config; LoRA merged with scale
    /// `1/r`). `adapter` (a safetensors with only the `transformer.*_lora_A/_B` tensors, e.g. the StdGEN++
    /// face branch) adds a second copy of just the LoRA-affected transformer projections, merged from the
    /// base weights and the adapter's factors, used by [`Branch::Adapter`]; it needs base weights with
    /// unmerged LoRA.
    ///
    /// The host structs are the CPU reference's ([`crate::nn::load`]), built one layer at a time and dropped
    /// once uploaded, and the file pages read for a layer are released after it, so host memory stays near
    /// one copy of the weights (the device's) plus a layer.
    pub fn load(gpu: &Gpu, weights: &Weights, adapter: Option<&Weights>) -> Result<Model> {
        let cfg = weights.config().clone();
        cfg.validate()?;
        weights.check_layout(&cfg)?;
        if cfg.camera_dim != CAMERA_DIM {
            return Err(Error::invalid(format!(
                "model config: camera_dim {} (the input cameras have {CAMERA_DIM} values)",
                cfg.camera_dim
            )));
        }
        if adapter.is_some() && weights.lora_merged() {
            return Err(Error::invalid(
                "a LoRA adapter needs base weights with unmerged LoRA; these have it merged",
            ));
        }
        let b = Budget::new(u64::MAX);
        let encoder = Encoder::load(gpu, &b, weights, &cfg)?;
        let transformer = Transformer::load(gpu, &b, weights, adapter, &cfg)?;
        let decoder = Arc::new(DeviceDecoder::new(
            gpu,
            &b,
            Arc::new(Decoder::load(weights, &cfg)?),
        )?);
        Ok(Model {
            gpu: gpu.clone(),
            cfg,
            encoder,
            transformer,
            decoder,
            weight_bytes: b.used(),
        })
    }

    /// The model config.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Whether a second adapter was loaded.
    pub fn has_adapter(&self) -> bool {
        self.transformer.has_adapter()
    }

    /// Device bytes held by the weights.
    pub fn weight_bytes(&self) -> u64 {
        self.weight_bytes
    }

    /// The triplane field of `planes` on this model's decoder (device resident; its CPU methods use the
    /// CPU reference on a host copy of the planes).
    pub fn field(&self, planes: Planes) -> Result<TriplaneField> {
        TriplaneField::on_device(self.decoder.clone(), planes.tensor)
    }

    /// Runs encoder and transformer on `images` (`[6, 3, S, S]`, RGB in [0,1], S = `input_image_size`) and
    /// `cameras` (`[6, 16]`), returning the triplanes `[3, C, 2L, 2L]` on the device. With `trace`, every
    /// intermediate the CPU reference records is downloaded under the same golden name and shape.
    /// `progress` is called with the fraction done between submissions; returning false cancels
    /// ([`Error::Cancelled`]).
    pub fn forward(
        &self,
        images: &[f32],
        cameras: &[f32],
        branch: Branch,
        trace: Option<&mut Trace>,
        progress: &mut dyn FnMut(f32) -> bool,
    ) -> Result<Planes> {
        self.forward_timed(
            images,
            cameras,
            branch,
            trace,
            progress,
            &mut ForwardStats::default(),
        )
    }

    /// [`Model::forward`] that also accumulates the GPU time of each stage into `stats`.
    pub fn forward_timed(
        &self,
        images: &[f32],
        cameras: &[f32],
        branch: Branch,
        trace: Option<&mut Trace>,
        progress: &mut dyn FnMut(f32) -> bool,
        stats: &mut ForwardStats,
    ) -> Result<Planes> {
        let c = &self.cfg;
        check_forward_inputs(images, cameras, c.input_image_size)?;
        self.transformer.check_branch(branch)?;
        let mut run = Run {
            trace,
            progress,
            stats,
            done: 0.0,
            steps: (Encoder::steps(c) + Transformer::steps(c)) as f32,
        };
        let cond = self
            .encoder
            .forward(&self.gpu, c, images, cameras, &mut run)?;
        let planes = self
            .transformer
            .forward(&self.gpu, c, cond, branch, &mut run)?;
        Ok(Planes {
            tensor: planes,
            channels: c.triplane_dim,
            res: 2 * c.triplane_low_res,
        })
    }
}
