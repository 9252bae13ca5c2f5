//! The diffusion sampler of the multi-view and canonicalisation stages: the DDIM scheduler configured from a
//! checkpoint's `scheduler/scheduler_config.json` ([`ddim`]) and the seeded Gaussian noise source used where
//! the caller supplies no noise ([`noise`]); the latent autoencoder of both pipelines ([`vae`], and on the CPU
//! references [`vae_reference`])
//! and its image and latents files ([`latents`]); the CLIP vision tower with projection ([`clip`]) and its
//! image preprocessing ([`preprocess`]); the CLIP text encoder ([`clip_text`]) and its BPE tokenizer
//! ([`tokenizer`]).

pub mod clip;
pub mod clip_text;
pub mod ddim;
pub mod latents;
pub mod noise;
pub mod preprocess;
pub mod tokenizer;
pub mod vae;
pub mod vae_reference;

pub use clip::{ClipConfig, ClipOutput, ClipVision};
pub use clip_text::{ClipText, ClipTextConfig};
pub use ddim::{BetaSchedule, Ddim, DdimConfig, TimestepSpacing};
pub use noise::GaussianNoise;
pub use tokenizer::Tokenizer;
pub use vae::{Vae, VaeConfig};
