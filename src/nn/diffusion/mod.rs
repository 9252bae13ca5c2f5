//! The diffusion sampler of the multi-view and canonicalisation stages: the DDIM scheduler configured from a
//! checkpoint's `scheduler/scheduler_config.json` ([`ddim`]) and the seeded Gaussian noise source used where
//! the caller supplies no noise ([`noise`]); the latent autoencoder of both pipelines ([`vae`], and on the CPU
//! references [`vae_reference`])
//! and its image and latents files ([`latents`]); the CLIP vision tower with projection ([`clip`]) and its
//! image preprocessing ([`preprocess`]); the UNets ([`unet`], [`unet_config`]), the pipelines
//! ([`multiview`], [`canonicalize`]) and what they share ([`sampling`]); the CLIP text encoder ([`clip_text`]) and its BPE tokenizer
//! ([`tokenizer`]).

pub mod canonicalize;
pub mod clip;
pub mod clip_text;
pub mod convert;
pub mod ddim;
pub mod latents;
pub mod multiview;
pub mod noise;
pub mod preprocess;
pub mod sampling;
pub mod tokenizer;
pub mod unet;
pub mod unet_config;
pub mod vae;
pub mod vae_reference;

pub use canonicalize::CanonicalizePipeline;
pub use clip::{ClipConfig, ClipOutput, ClipVision};
pub use clip_text::{ClipText, ClipTextConfig};
pub use ddim::{BetaSchedule, Ddim, DdimConfig, TimestepSpacing};
pub use multiview::MultiviewPipeline;
pub use noise::GaussianNoise;
pub use sampling::{Draws, SamplerOptions};
pub use tokenizer::Tokenizer;
pub use unet::{RefMode, UNet, UNetInput, UNetOutput, UNetRole};
pub use unet_config::{UNetConfig, UNetKind};
pub use vae::WeightPrecision;
pub use vae::{Vae, VaeConfig};
