//! `stdgen`: the headless command line of the SDK (the same operations as the C ABI).

use clap::{Parser, Subcommand};
#[path = "stdgen_cli/diffusion.rs"]
mod diffusion_cli;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use stdgen::gpu::{DeviceChoice, Gpu, GpuOptions};
use stdgen::mesh::atlas::AtlasOptions;
use stdgen::pipeline::bake::TextureOptions;
use stdgen::pipeline::{self, GenerateOptions, TriangleBudget};
use stdgen::{Error, Result};

#[derive(Parser)]
#[command(
    name = "stdgen",
    version,
    about = "Layered 3D anime characters on Vulkan compute"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
// One value parsed once per run: the size of the biggest variant does not matter.
#[allow(clippy::large_enum_variant)]
enum Command {
    /// Generate a layered character and write it as GLB. Without --model the built-in analytic reference
    /// character is used.
    Generate {
        /// Output GLB file.
        #[arg(long, default_value = "character.glb")]
        out: PathBuf,
        /// FlexiCubes grid XxYxZ (Z is the height).
        #[arg(long, default_value = "256x256x384")]
        grid: String,
        /// Evaluate every grid vertex instead of the coarse-to-fine proposal.
        #[arg(long)]
        dense: bool,
        /// Comma-separated layers: body, cloth, hair, whole, nohair.
        #[arg(long, default_value = "body,cloth,hair")]
        layers: String,
        /// Device index or name substring (see `stdgen devices`).
        #[arg(long)]
        device: Option<String>,
        /// Device-memory budget in MiB.
        #[arg(long, default_value_t = 4096)]
        budget_mib: u64,
        /// Triangles per layer after clean-up: `game` (the default: body 40k, cloth 40k, hair 25k), `full`
        /// (every triangle; then vertex colours, as a UV atlas needs a budget), one count for every layer, or
        /// `body=N,cloth=N,hair=N` (unnamed layers keep the game budget; meshoptimizer simplification).
        #[arg(long)]
        triangles: Option<String>,
        /// Bake N x N textures per layer (16..=4096, default 1024; base colour and normal map, embedded as
        /// PNG) in a UV atlas per layer, written with TEXCOORD_0 and TANGENT.
        #[arg(long, value_name = "N")]
        texture_size: Option<u32>,
        /// Vertex colours instead of baked textures (no UV atlas; with --texture-size N the atlas is still
        /// made, sized for N x N, which must then be a multiple of 4 in 64..=4096).
        #[arg(long)]
        no_textures: bool,
        /// No face chart and no face layers (no iris or brow/lash primitives).
        #[arg(long)]
        no_face: bool,
        /// Write the face input of the learned-model slot into DIR (crop.png,
        /// classes.png, crop_to_uv.json), also when no eyes were found.
        #[arg(long, value_name = "DIR")]
        face_input_out: Option<PathBuf>,
        /// Replace the face layers with an external model's, read from DIR
        /// (brow_lash.png, base_skin.png, iris.png, RGBA8 at the crop's size), before writing the GLB.
        #[arg(long, value_name = "DIR")]
        face_layers: Option<PathBuf>,
        /// With --model, --views and textures: bake the base colour from the field alone, without taking
        /// colour from the input views where they see the surface (back-projection, on by default).
        #[arg(long)]
        no_back_projection: bool,
        /// Keep every connected component (by default components under 2 voxels across, or enclosed in
        /// another one of their layer, are removed).
        #[arg(long)]
        keep_islands: bool,
        /// Extra levels of detail per layer: a count N (1/2, 1/4, ... 1/2^N of LOD0's triangles) or
        /// decreasing ratios (`0.5,0.25`); index buffers over LOD0's vertices, written as MSFT_lod
        /// meshes. Default 0 (LOD0 only: levels cost a simplification each and not every engine uses them).
        #[arg(long, value_name = "N|R,R,...")]
        lods: Option<String>,
        /// S-LRM weights (safetensors from `stdgen convert`); without it the reference character is used.
        #[arg(long)]
        model: Option<PathBuf>,
        /// StdGEN++ face adapter weights (LoRA tensors only), loaded into their own transformer copy.
        #[arg(long)]
        face_model: Option<PathBuf>,
        /// The six input views: one folder holding 0.png ... 5.png, or six image paths in camera order.
        #[arg(long, num_args = 1..)]
        views: Vec<PathBuf>,
        /// One picture instead of --views (the diffusion front end).
        #[command(flatten)]
        picture: diffusion_cli::PictureArgs,
    },
    /// Turn a picture of a character in any pose into the A-pose front image (StdGEN's canonicalization
    /// diffusion: reference UNet + main UNet, DDIM), written as PNG.
    Canonicalize {
        /// The canonicalization pipeline folder (StdGEN-canonicalize layout: ref_unet/, unet/, vae/,
        /// image_encoder/, text_encoder/, tokenizer/, scheduler-zerosnr/).
        #[arg(long)]
        model: PathBuf,
        /// The picture (PNG/JPEG; alpha is the matte).
        #[arg(long)]
        image: PathBuf,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Image size HxW (multiples of the pipeline's 64; released 1024x640).
        #[arg(long, default_value = "1024x640")]
        size: String,
        /// Sampler settings.
        #[command(flatten)]
        sampler: diffusion_cli::Sampler,
        /// Device index or name substring.
        #[arg(long)]
        device: Option<String>,
    },
    /// Generate the six views (normal and colour) of an A-pose front image with StdGEN's multi-view
    /// diffusion: writes OUT/level{L}/normal_{j}.png and color_{j}.png per level.
    Multiview {
        /// The multi-view pipeline folder (StdGEN-multiview layout plus prompt_embeds.safetensors).
        #[arg(long)]
        model: PathBuf,
        /// The A-pose front image (PNG/JPEG; alpha composited on white).
        #[arg(long)]
        image: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Image size HxW (multiples of the pipeline's 64; released 1024x576).
        #[arg(long, default_value = "1024x576")]
        size: String,
        /// Levels to sample (0 = the whole character; the released run samples 0,1,2).
        #[arg(long, default_value = "0,1,2")]
        levels: String,
        /// Sampler settings.
        #[command(flatten)]
        sampler: diffusion_cli::Sampler,
        /// Device index or name substring.
        #[arg(long)]
        device: Option<String>,
    },
    /// Convert a PyTorch checkpoint (.pth state_dict) to stdgen's safetensors weights, checking every tensor
    /// against the model layout. No Python needed.
    ///
    /// With --stage multiview|canonicalize: a released diffusers checkpoint folder (StdGEN-multiview-1024,
    /// StdGEN-canonicalize-1024; safetensors or .bin per component) into a stdgen pipeline folder, every
    /// component's keys and shapes checked (and each .bin record's CRC-32).
    Convert {
        /// Input .pth checkpoint (or the pipeline's checkpoint folder with --stage).
        input: PathBuf,
        /// Output .safetensors file (or a new folder with --stage).
        output: PathBuf,
        /// slrm (default), multiview or canonicalize.
        #[arg(long, default_value = "slrm")]
        stage: String,
        /// --stage multiview: the folder holding normal_embeds.pt and clr_embeds.pt (the StdGEN
        /// repository's multiview/fixed_prompt_embeds_6view).
        #[arg(long)]
        prompt_embeds: Option<PathBuf>,
        /// JSON with the `meshslrm_kwargs` and `vit_config` objects of the model (default: released StdGEN).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Store float16 (the default for full-size diffusion pipelines; the S-LRM's default is float32).
        #[arg(long, conflicts_with = "float32")]
        half: bool,
        /// --stage multiview|canonicalize: store float32 even for a full-size pipeline.
        #[arg(long)]
        float32: bool,
        /// Merge the LoRA adapter into the weights (W + B A / r) instead of keeping it separate.
        #[arg(long)]
        merge_lora: bool,
    },
    /// Run the model on a safetensors input (`images` [1,6,3,S,S], `cameras` [1,6,16], optional `points`
    /// [1,M,3]) and write the intermediates under the reference run's names (diff against any reference).
    /// With --stage multiview|canonicalize, run that diffusion pipeline (--model: its folder) on a case's
    /// inputs and noise draws (the golden mv_tiny / canon_tiny names) instead.
    Trace {
        /// Weights (safetensors from `stdgen convert`), or the diffusion pipeline's folder.
        #[arg(long)]
        model: PathBuf,
        /// slrm (the S-LRM, default), multiview or canonicalize.
        #[arg(long, default_value = "slrm")]
        stage: String,
        /// Diffusion stages: guidance scale (default: the released 3 for multiview, 5 for canonicalize).
        #[arg(long)]
        guidance: Option<f32>,
        /// Diffusion stages: DDIM eta (default: the released 1 for multiview, 0 for canonicalize).
        #[arg(long)]
        eta: Option<f32>,
        /// Face adapter, for `--branch face`.
        #[arg(long)]
        face_model: Option<PathBuf>,
        /// `body` (the main LoRA) or `face` (the adapter).
        #[arg(long, default_value = "body")]
        branch: String,
        /// Input safetensors.
        #[arg(long)]
        input: PathBuf,
        /// Output safetensors.
        #[arg(long)]
        out: PathBuf,
        /// FlexiCubes grid XxYxZ (default: the model's configuration).
        #[arg(long)]
        grid: Option<String>,
        /// Device index or name substring.
        #[arg(long)]
        device: Option<String>,
    },
    /// List the Vulkan devices and their limits.
    Devices,
    /// Split a front face image into its layers (base_skin.png, iris.png, brow_lash.png, eye_mask.png) and
    /// write the gaze contract (gaze.json); fails with "no eyes found: <reason>" and writes nothing when
    /// the eyes are closed, hidden or absent.
    Face {
        /// Front image (PNG/JPEG, RGBA8).
        #[arg(
            long,
            required_unless_present = "reference",
            conflicts_with = "reference"
        )]
        image: Option<PathBuf>,
        /// Class map of the image (grey PNG: 0 hair, 1 face skin, 2 body skin, 3 cloth, 255 background).
        #[arg(long, conflicts_with = "reference")]
        classes: Option<PathBuf>,
        /// Render the analytic reference character's face from the front (CPU) and decompose that; also
        /// writes front.png and classes.png.
        #[arg(long)]
        reference: bool,
        /// Side of the reference render, pixels.
        #[arg(long, default_value_t = 256)]
        size: u32,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Render the six input views of the analytic reference character on the GPU through the model's input
    /// cameras (sphere tracing, white background): writes 0.png ... 5.png (usable as `generate --views`)
    /// and classes_0.png ... classes_5.png (0 hair, 1 face skin, 2 body skin, 3 cloth, 255 background).
    RenderViews {
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Side of each view, pixels (the model reads 320).
        #[arg(long, default_value_t = 320)]
        size: u32,
        /// Device index or name substring (see `stdgen devices`).
        #[arg(long)]
        device: Option<String>,
    },
    /// Print a diffusers DDIM `scheduler_config.json` as stdgen reads it, the timesteps for --steps, and per
    /// step the alpha products the sampler uses (check a checkpoint's scheduler with it).
    Scheduler {
        /// The checkpoint's `scheduler/scheduler_config.json`.
        #[arg(long)]
        config: PathBuf,
        /// Number of inference steps.
        #[arg(long)]
        steps: usize,
        /// DDIM eta, for the printed noise factor std_dev_t.
        #[arg(long, default_value_t = 0.0)]
        eta: f32,
    },
    /// Run the diffusion pipelines' VAE (diffusers AutoencoderKL): --encode an image (sides multiples of
    /// the VAE's downscale, 8 for the released model) into latents (`mode() * scaling_factor`, safetensors
    /// tensor `latents`), or --decode such latents into a PNG.
    Vae {
        /// The diffusers VAE folder (`config.json`, `diffusion_pytorch_model.safetensors`).
        #[arg(long)]
        model: PathBuf,
        /// PNG/JPEG image to encode.
        #[arg(long, conflicts_with = "decode", required_unless_present = "decode")]
        encode: Option<PathBuf>,
        /// Latents safetensors file to decode.
        #[arg(long)]
        decode: Option<PathBuf>,
        /// Output: latents.safetensors (--encode) or image.png (--decode; several images get -<i>).
        #[arg(long)]
        out: PathBuf,
        /// Device index or name substring.
        #[arg(long)]
        device: Option<String>,
        /// Store the convolution and Linear weights as float16 (half the device memory; sums stay f32).
        /// Default: as the folder stores them.
        #[arg(long, conflicts_with = "float32")]
        half: bool,
        /// Store the convolution and Linear weights as float32, whatever the folder stores.
        #[arg(long)]
        float32: bool,
    },
    /// Encode a picture with a CLIP vision tower with projection (a diffusers pipeline's `image_encoder/`
    /// folder): prints the `image_embeds` shape and L2 norm, and writes them (safetensors tensor
    /// `image_embeds`) with --out.
    Clip {
        /// The transformers image encoder folder (`config.json`, `model.safetensors`).
        #[arg(long)]
        model: PathBuf,
        /// PNG/JPEG picture (alpha composited on white).
        #[arg(long)]
        image: PathBuf,
        /// Output embeddings file (safetensors).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Which pipeline's preprocessing: multiview (kornia align-corners bicubic) or canonicalize
        /// (torchvision antialiased bicubic).
        #[arg(long, default_value = "multiview")]
        preprocess: String,
        /// Also write every intermediate (`clip_pixel_values` ... `clip_image_embeds`, the golden cases'
        /// names and shapes) to this safetensors file.
        #[arg(long)]
        trace: Option<PathBuf>,
        /// Device index or name substring.
        #[arg(long)]
        device: Option<String>,
        /// Store the convolution and Linear weights as float16 (half the device memory; sums stay f32).
        /// Default: as the folder stores them.
        #[arg(long, conflicts_with = "float32")]
        half: bool,
        /// Store the convolution and Linear weights as float32, whatever the folder stores.
        #[arg(long)]
        float32: bool,
    },
    /// Encode prompts with a CLIP text encoder (a pipeline folder holding `text_encoder/` and `tokenizer/`):
    /// prints the shape and L2 norm and writes `[n, 77, D]` (safetensors tensor `text_embeddings`).
    TextEmbed(TextEmbedArgs),
}

fn init_log() {
    stdgen::log::set_sink(
        stdgen::log::Level::Info,
        Some(Box::new(|level, msg| {
            eprintln!("[{}] {msg}", format!("{level:?}").to_lowercase())
        })),
    );
}

fn open_gpu(device: &Option<String>) -> Result<Gpu> {
    let device = device
        .as_deref()
        .map(DeviceChoice::parse)
        .unwrap_or_default();
    Gpu::new(&GpuOptions {
        device,
        validation: None,
    })
}

/// Peak resident set size of this process in bytes (VmHWM), where the OS reports it.
fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn mib(b: u64) -> f64 {
    b as f64 / (1024.0 * 1024.0)
}

fn print_stats(stats: &stdgen::extract::options::ExtractStats, wall: f64) {
    eprintln!("stage        wall [s]   gpu [s]");
    for s in &stats.stages {
        eprintln!("{:<12} {:>8.3}  {:>8.3}", s.name, s.wall_s, s.gpu_s);
    }
    eprintln!("total wall   {wall:>8.3} s");
    eprintln!(
        "field evaluations {}  cube weights {}  active bricks {}/{}",
        stats.field_evals, stats.cube_weight_evals, stats.active_bricks, stats.total_bricks
    );
    // Over 1 when the device binds less than the lattice's vertex arrays (`STDGEN_MAX_BINDING_BYTES`).
    eprintln!("lattice binding chunks {}", stats.lattice_chunks);
    eprintln!(
        "peak device memory {:.1} MiB  peak host RSS {}",
        mib(stats.peak_device_bytes),
        peak_rss()
            .map(|b| format!("{:.1} MiB", mib(b)))
            .unwrap_or_else(|| "n/a".into())
    );
}

/// The mesh options of `generate`.
struct MeshOptions {
    triangles: Option<String>,
    keep_islands: bool,
    lods: Option<String>,
    texture_size: Option<u32>,
    no_textures: bool,
    no_face: bool,
    face_input_out: Option<PathBuf>,
    face_layers: Option<PathBuf>,
    no_back_projection: bool,
}

/// The model inputs of `generate`.
struct Inputs {
    device: Option<String>,
    model: Option<PathBuf>,
    face_model: Option<PathBuf>,
    views: Vec<PathBuf>,
    picture: diffusion_cli::PictureArgs,
}

fn generate(
    out: PathBuf,
    grid: String,
    dense: bool,
    layers: String,
    budget_mib: u64,
    mesh: MeshOptions,
    inputs: Inputs,
) -> Result<()> {
    let device = inputs.device.clone();
    // The defaults are a game asset: game triangle budgets, 1024x1024 textures and the face layers. `--triangles
    // full` alone means vertex colours (an atlas of a full-resolution layer takes minutes); with an explicit
    // --texture-size it is refused by `GenerateOptions::validate`, naming the layer.
    let full_mesh = mesh
        .triangles
        .as_deref()
        .is_some_and(|t| matches!(t.trim(), "full" | "0"));
    let triangles = mesh.triangles.as_deref().unwrap_or("game");
    let texture_size = match mesh.texture_size {
        Some(n) => Some(n),
        None if full_mesh || mesh.no_textures => None,
        None => Some(stdgen::pipeline::bake::DEFAULT_TEXTURE_SIZE),
    };
    if full_mesh && mesh.texture_size.is_none() && !mesh.no_textures {
        eprintln!(
            "--triangles full: vertex colours, no textures (a UV atlas needs a triangle budget)"
        );
    }
    let textures = match texture_size {
        Some(size) if !mesh.no_textures => {
            let t = TextureOptions {
                size,
                ..Default::default()
            };
            t.validate()
                .map_err(|e| Error::invalid(format!("--texture-size: {}", e.message())))?;
            Some(t)
        }
        _ => None,
    };
    let atlas = match (texture_size, &textures) {
        (_, Some(t)) => Some(t.atlas()),
        (Some(texture_size), None) => Some(AtlasOptions {
            texture_size,
            ..Default::default()
        }),
        (None, None) => None,
    };
    let opts = GenerateOptions {
        triangles: TriangleBudget::parse_over(triangles, TriangleBudget::game())?,
        atlas,
        textures,
        face: !mesh.no_face,
        min_island_voxels: if mesh.keep_islands {
            0.0
        } else {
            stdgen::pipeline::DEFAULT_MIN_ISLAND_VOXELS
        },
        grid: pipeline::parse_grid(&grid)?,
        layers: pipeline::parse_layers(&layers)?,
        coarse_to_fine: !dense,
        memory_budget: budget_mib
            .checked_mul(1 << 20)
            .ok_or_else(|| Error::invalid(format!("--budget-mib {budget_mib} is too large")))?,
        lods: match &mesh.lods {
            Some(s) => stdgen::mesh::lod::parse_lods(s)
                .map_err(|e| Error::invalid(format!("--lods: {}", e.message())))?,
            None => Vec::new(),
        },
        lod_seams: Default::default(),
    };
    opts.validate()?;
    let view_paths = pipeline::view_paths(&inputs.views)?;
    if inputs.model.is_none() && (!view_paths.is_empty() || inputs.face_model.is_some()) {
        return Err(Error::invalid("--views and --face-model need --model"));
    }
    let picture = inputs.picture.picture.clone();
    if picture.is_some() && !view_paths.is_empty() {
        return Err(Error::invalid("--picture and --views exclude each other"));
    }
    if picture.is_some() && inputs.model.is_none() {
        return Err(Error::invalid(
            "--picture needs --model (the S-LRM weights the six generated views feed)",
        ));
    }
    if inputs.model.is_some() && view_paths.is_empty() && picture.is_none() {
        return Err(Error::invalid(
            "--model needs --views (a folder with 0.png ... 5.png, or six images) or --picture",
        ));
    }
    if inputs.model.is_none() {
        eprintln!("no --model given: generating the built-in analytic reference character");
    }
    let gpu = open_gpu(&device)?;
    let t0 = Instant::now();
    let mut last = (0u32, -1.0f32);
    let mut progress = |stage: stdgen::extract::options::Stage, f: f32| {
        let s = stage as u32;
        if s != last.0 || f - last.1 >= 0.25 || f >= 1.0 && last.1 < 1.0 {
            eprintln!("{stage:?}: {:>3.0}%", f * 100.0);
            last = (s, f);
        }
        true
    };
    let mut c = match &inputs.model {
        None => pipeline::generate_reference(&gpu, &opts, &mut progress)?,
        Some(m) => {
            let model = pipeline::load_model(&gpu, m, inputs.face_model.as_deref())?;
            eprintln!(
                "loaded {} ({:.1} MiB of weights on the device)",
                m.display(),
                mib(model.weight_bytes())
            );
            let size = model.config().input_image_size;
            let views = match &picture {
                Some(p) => diffusion_cli::picture_views(&gpu, &inputs.picture, p, size)?,
                None => pipeline::read_views(&view_paths, size)?,
            };
            pipeline::generate_from_views_with(
                &gpu,
                &model,
                &views,
                &opts,
                !mesh.no_back_projection,
                &mut progress,
            )?
        }
    };
    // With STDGEN_VALIDATION=1 a validation message is a failure, and nothing is written.
    gpu.check_validation()?;
    face_slot(&mut c, &mesh)?;
    stdgen::export::save_glb(&c, &out)?;
    let wall = t0.elapsed().as_secs_f64();
    for l in &c.layers {
        eprintln!(
            "layer {:<6} {:>8} vertices {:>8} triangles{}",
            l.layer.name(),
            l.mesh.positions.len(),
            l.mesh.n_triangles(),
            if l.empty { " (empty)" } else { "" }
        );
        if let Some(a) = &l.atlas {
            eprintln!(
                "      atlas {} charts, utilisation {:.3}, L2 stretch {:.3}, {} -> {} vertices, {:.2} s",
                a.charts, a.utilisation, a.stretch, a.vertices_before, a.vertices_after, a.time_s
            );
        }
        for (k, d) in l.lods.iter().enumerate() {
            eprintln!(
                "      LOD{} {:>8} triangles (ratio {}), error {:.2e}, screen coverage {:.4}, {:.3} s",
                k + 1,
                d.n_triangles(),
                d.ratio,
                d.error,
                d.screen_coverage,
                d.time_s
            );
        }
        if let Some(t) = &l.textures {
            let s = &t.stats;
            eprintln!(
                "      bake {}x{}: {} covered, {} gutter, {} push-pull texels, {:.1}% projected to |sdf| < 0.01 voxel, {} texels from the input views, {:.2} s",
                t.base_color.width,
                t.base_color.height,
                s.covered,
                s.gutter,
                s.filled,
                100.0 * s.converged as f64 / (s.covered + s.gutter).max(1) as f64,
                s.from_views,
                s.time_s
            );
        }
    }
    if let Some(f) = &c.face {
        eprintln!("{}", f.describe());
    } else if opts.face
        && opts.textures.is_some()
        && opts.layers.contains(&stdgen::field::Layer::Body)
    {
        eprintln!("face: no face layers (no front-facing face skin on the body layer)");
    }
    print_stats(&c.stats, wall);
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// `--face-input-out` and `--face-layers` of `generate`.
fn face_slot(c: &mut pipeline::Character, mesh: &MeshOptions) -> Result<()> {
    if mesh.face_input_out.is_none() && mesh.face_layers.is_none() {
        return Ok(());
    }
    let f = c.face.as_ref().ok_or_else(|| {
        Error::invalid(
            "--face-input-out / --face-layers: the character has no face chart (they need \
             textures, the body layer and no --no-face)",
        )
    })?;
    let [_, _, w, h] = f.crop;
    if let Some(dir) = &mesh.face_input_out {
        let written = stdgen::face::files::write_face_input(
            dir,
            &f.input.rgba,
            &f.input.classes,
            f.crop,
            f.texture_size,
            f.crop_to_uv_affine(),
        )?;
        for p in written {
            eprintln!("wrote {}", p.display());
        }
    }
    if let Some(dir) = &mesh.face_layers {
        let [brow_lash, base_skin, iris] = stdgen::face::files::read_face_layers(dir, w, h)?;
        let layers = stdgen::face::ExternalLayers {
            brow_lash: &brow_lash,
            base_skin: &base_skin,
            iris: &iris,
        };
        pipeline::set_face_layers(c, &layers).map_err(|e| match e {
            Error::InvalidArgument(m) => {
                Error::InvalidArgument(format!("--face-layers {}: {m}", dir.display()))
            }
            e => e,
        })?;
        eprintln!("face layers from {}", dir.display());
    }
    Ok(())
}

fn convert(
    input: PathBuf,
    output: PathBuf,
    config: Option<PathBuf>,
    half: bool,
    merge_lora: bool,
) -> Result<()> {
    use stdgen::nn::{config::ModelConfig, convert};
    let config = config
        .map(|p| ModelConfig::from_config_file(&p))
        .transpose()?;
    let t0 = Instant::now();
    let r = convert::convert(
        &input,
        &output,
        &convert::ConvertOptions {
            config,
            half,
            merge_lora,
        },
    )?;
    eprintln!(
        "wrote {}: {} tensors, {} parameters, {:.1} MiB ({}{}) in {:.2} s",
        output.display(),
        r.tensors,
        r.parameters,
        mib(r.bytes),
        if r.half { "float16" } else { "float32" },
        if r.lora_merged {
            ", LoRA merged"
        } else {
            ", LoRA separate"
        },
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn trace(
    model: PathBuf,
    face_model: Option<PathBuf>,
    branch: String,
    input: PathBuf,
    out: PathBuf,
    grid: Option<String>,
    device: Option<String>,
) -> Result<()> {
    use stdgen::nn::Branch;
    let branch = match branch.as_str() {
        "body" => Branch::Main,
        "face" if face_model.is_some() => Branch::Adapter,
        "face" => return Err(Error::invalid("--branch face needs --face-model")),
        other => {
            return Err(Error::invalid(format!(
                "unknown branch '{other}' (body or face)"
            )))
        }
    };
    let gpu = open_gpu(&device)?;
    let m = pipeline::load_model(&gpu, &model, face_model.as_deref())?;
    let cfg = m.config();
    let scale = [
        cfg.grid_scale_xy as f32,
        cfg.grid_scale_xy as f32,
        cfg.grid_scale_z as f32,
    ];
    let res = match grid {
        Some(g) => pipeline::parse_grid(&g)?,
        None => {
            let r = |v: usize| {
                u32::try_from(v).map_err(|_| Error::invalid(format!("model grid {v} too large")))
            };
            [r(cfg.grid_res_xy)?, r(cfg.grid_res_xy)?, r(cfg.grid_res_z)?]
        }
    };
    let spec = stdgen::field::GridSpec { res, scale };
    let t0 = Instant::now();
    let names = stdgen::pipeline::trace::trace(&gpu, &m, &input, &out, spec, branch)?;
    gpu.check_validation()?;
    eprintln!(
        "wrote {} tensors to {} in {:.2} s",
        names.len(),
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn devices() -> Result<()> {
    let list = Gpu::devices()?;
    if list.is_empty() {
        println!("no Vulkan devices");
    }
    for d in list {
        let l = &d.limits;
        // The type as the C header names it (stdgen_device_info.device_type).
        let (code, constant) = stdgen::ffi::device_type_code(d.device_type);
        println!(
            "{}: {} ({}, {constant} = {code}, Vulkan {}){}",
            d.index,
            d.name,
            d.device_type,
            d.api_version,
            if d.usable() { "" } else { " [unusable]" }
        );
        println!(
            "   device-local {:.0} MiB, max storage binding {:.0} MiB, shared memory {} KiB, workgroups {:?}, invocations {}, push constants {} B, subgroup {}, timestamp {} ns",
            mib(l.device_local_bytes),
            mib(l.max_storage_buffer_range),
            l.max_compute_shared_memory_size / 1024,
            l.max_compute_work_group_count,
            l.max_compute_work_group_invocations,
            l.max_push_constants_size,
            l.subgroup_size,
            l.timestamp_period_ns
        );
    }
    Ok(())
}

fn scheduler(config: PathBuf, steps: usize, eta: f32) -> Result<()> {
    let mut s = stdgen::nn::diffusion::Ddim::from_file(&config)?;
    println!("{}", s.config());
    let ts = s.set_timesteps(steps)?.to_vec();
    println!("final_alpha_cumprod: {}", s.final_alpha_cumprod());
    println!("timesteps ({steps}): {ts:?}");
    println!("step      t prev_t  alpha_prod_t  alpha_prod_t_prev  std_dev_t (eta {eta})");
    for (i, &t) in ts.iter().enumerate() {
        let n = s.step_numbers(t, eta)?;
        println!(
            "{i:4} {t:6} {:6}  {:.9}  {:.9}  {:.9}",
            n.prev_t, n.alpha_prod_t, n.alpha_prod_t_prev, n.std_dev_t
        );
    }
    Ok(())
}

fn vae(
    model: PathBuf,
    encode: Option<PathBuf>,
    decode: Option<PathBuf>,
    out: PathBuf,
    device: Option<String>,
    precision: stdgen::nn::diffusion::WeightPrecision,
) -> Result<()> {
    use stdgen::nn::diffusion::latents;
    let gpu = open_gpu(&device)?;
    let t0 = Instant::now();
    let vae = stdgen::nn::diffusion::Vae::load_with(&gpu, &model, precision)?;
    let cfg = vae.config().clone();
    eprintln!(
        "loaded {} in {:.2} s ({} bytes of weights on the device)",
        model.display(),
        t0.elapsed().as_secs_f64(),
        vae.weight_bytes()
    );
    let t1 = Instant::now();
    match (encode, decode) {
        (Some(image), None) => {
            let (pixels, shape) = latents::read_image(&image, cfg.downscale())?;
            let enc = vae.encode(&pixels, shape, None)?;
            latents::write_latents(&out, &enc.latents, enc.latent_shape, cfg.scaling_factor)?;
            eprintln!(
                "encoded {} {shape:?} -> {} {:?} in {:.2} s",
                image.display(),
                out.display(),
                enc.latent_shape,
                t1.elapsed().as_secs_f64()
            );
        }
        (None, Some(file)) => {
            let (z, shape) = latents::read_latents(&file)?;
            let images = vae.decode(&z, shape, None)?;
            let f = cfg.downscale();
            let out_shape = [shape[0], cfg.out_channels, shape[2] * f, shape[3] * f];
            let written = latents::write_images(&out, &images, out_shape)?;
            eprintln!(
                "decoded {} {shape:?} -> {written:?} in {:.2} s",
                file.display(),
                t1.elapsed().as_secs_f64()
            );
        }
        _ => {
            return Err(Error::invalid(
                "vae: give exactly one of --encode IMAGE or --decode LATENTS",
            ))
        }
    }
    Ok(())
}

fn render_views(out: PathBuf, size: u32, device: Option<String>) -> Result<()> {
    use stdgen::face::files;
    use stdgen::field::render;
    let cams = stdgen::nn::cameras::INPUT_CAMERAS
        .iter()
        .map(|row| render::PinholeCamera::from_input_camera(row, size, size, render::INPUT_REACH))
        .collect::<Result<Vec<_>>>()?;
    let gpu = open_gpu(&device)?;
    let t0 = Instant::now();
    let mut files_out = Vec::new();
    for (v, cam) in cams.iter().enumerate() {
        let r = render::render_reference_gpu(&gpu, cam, &render::TraceOptions::default())?;
        files_out.push((format!("{v}.png"), files::png_rgba8(size, size, &r.rgba)?));
        files_out.push((
            format!("classes_{v}.png"),
            files::png_l8(size, size, &r.classes)?,
        ));
    }
    std::fs::create_dir_all(&out).map_err(|e| Error::io(out.display(), e))?;
    for (name, bytes) in &files_out {
        stdgen::io::write_atomic(&out.join(name), bytes)?;
    }
    println!(
        "rendered {} views of {size}x{size} to {} in {:.2} s",
        cams.len(),
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn face(
    image: Option<PathBuf>,
    classes: Option<PathBuf>,
    reference: bool,
    size: u32,
    out: PathBuf,
) -> Result<()> {
    use stdgen::face::{self, files};
    use stdgen::field::render;
    let t0 = Instant::now();
    let (w, h, rgba, cls, proj, extra) = if reference {
        let cam = render::reference_face_camera(size)?;
        let field = stdgen::field::ReferenceCharacter::new();
        let r = render::render(&field, &cam, &render::TraceOptions::default())?;
        let extra = vec![
            ("front.png", files::png_rgba8(size, size, &r.rgba)?),
            ("classes.png", files::png_l8(size, size, &r.classes)?),
        ];
        let m = cam.pixel_to_model();
        (
            size,
            size,
            r.rgba,
            Some(r.classes),
            Some((m, r.depth)),
            extra,
        )
    } else {
        let path = image.ok_or_else(|| Error::invalid("face: give --image or --reference"))?;
        let img = files::read_rgba8(&path)?;
        let cls = match classes {
            Some(p) => {
                let (cw, ch, c) = files::read_classes(&p)?;
                if (cw, ch) != (img.width, img.height) {
                    return Err(Error::invalid(format!(
                        "face: class map {} is {cw}x{ch}, the image {} is {}x{}",
                        p.display(),
                        path.display(),
                        img.width,
                        img.height
                    )));
                }
                Some(c)
            }
            None => None,
        };
        (img.width, img.height, img.pixels, cls, None, Vec::new())
    };
    let input = face::FaceInput {
        width: w,
        height: h,
        rgba: &rgba,
        classes: cls.as_deref(),
        projection: proj.as_ref().map(|(m, d)| (*m, d.as_slice())),
    };
    match face::decompose(&input)? {
        face::FaceOutcome::Layers(layers) => {
            let written = files::write_layers(&out, &layers, &extra)?;
            for p in written {
                println!("wrote {}", p.display());
            }
            println!("face layers in {:.2} s", t0.elapsed().as_secs_f64());
            Ok(())
        }
        face::FaceOutcome::Unavailable(reason, msg) => {
            Err(Error::invalid(format!("no eyes found: {reason:?}: {msg}")))
        }
    }
}

fn clip(
    model: PathBuf,
    image: PathBuf,
    out: Option<PathBuf>,
    preprocess: String,
    trace: Option<PathBuf>,
    device: Option<String>,
    precision: stdgen::nn::diffusion::WeightPrecision,
) -> Result<()> {
    use stdgen::nn::diffusion::clip::{write_embeds, write_trace, Preprocess};
    let pre = match preprocess.as_str() {
        "multiview" => Preprocess::Multiview,
        "canonicalize" => Preprocess::Canonicalize,
        other => {
            return Err(Error::invalid(format!(
                "clip: --preprocess {other}: expected multiview or canonicalize"
            )))
        }
    };
    // The picture first: a bad file is refused before the device and the weights are touched.
    let (pixels, shape) = stdgen::nn::diffusion::latents::read_image(&image, 1)?;
    let gpu = open_gpu(&device)?;
    let t0 = Instant::now();
    let enc = stdgen::nn::diffusion::ClipVision::load_with(&gpu, &model, precision)?;
    eprintln!(
        "loaded {} in {:.2} s ({} bytes of weights on the device)",
        model.display(),
        t0.elapsed().as_secs_f64(),
        enc.weight_bytes()
    );
    let t1 = Instant::now();
    let mut tr = stdgen::nn::trace::Trace::default();
    let o = enc.encode_image(&pixels, shape, pre, trace.as_ref().map(|_| &mut tr))?;
    let p = enc.config().projection_dim;
    let norm = o
        .image_embeds
        .iter()
        .map(|&v| f64::from(v) * f64::from(v))
        .sum::<f64>()
        .sqrt();
    println!("image_embeds [1, {p}] norm {norm:.6}");
    if let Some(out) = &out {
        write_embeds(out, &o.image_embeds, 1, p)?;
    }
    if let Some(t) = &trace {
        write_trace(t, &tr)?;
        eprintln!("trace: {} tensors -> {}", tr.len(), t.display());
    }
    eprintln!(
        "encoded {} {shape:?} in {:.2} s{}",
        image.display(),
        t1.elapsed().as_secs_f64(),
        out.map(|o| format!(" -> {}", o.display()))
            .unwrap_or_default()
    );
    Ok(())
}

// `stdgen text-embed`: the CLIP text encoder of the canonicalisation pipeline.
#[derive(clap::Args)]
struct TextEmbedArgs {
    /// Pipeline folder holding `text_encoder/` (config.json, model.safetensors) and `tokenizer/`.
    #[arg(long)]
    model: PathBuf,
    /// A prompt (repeat for several; "" is the unconditional one).
    #[arg(long, required = true)]
    prompt: Vec<String>,
    /// Output embeddings file (safetensors).
    #[arg(long)]
    out: PathBuf,
    /// Device index or name substring.
    #[arg(long)]
    device: Option<String>,
}

fn text_embed(a: TextEmbedArgs) -> Result<()> {
    use stdgen::nn::diffusion::clip_text::write_text_embeds;
    use stdgen::nn::diffusion::{ClipText, Tokenizer};
    // The tokenizer first: a bad folder is refused before the device is touched.
    let tok = Tokenizer::load(&a.model.join("tokenizer"))?;
    let gpu = open_gpu(&a.device)?;
    let t0 = Instant::now();
    let enc = ClipText::load(&gpu, &a.model.join("text_encoder"))?;
    let prompts: Vec<&str> = a.prompt.iter().map(String::as_str).collect();
    let e = enc.encode_prompts(&tok, &prompts)?;
    let shape = [prompts.len(), tok.max_len(), enc.config().hidden_size];
    let norm = e.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>().sqrt();
    println!("text_embeddings {shape:?} norm {norm:.6}");
    write_text_embeds(&a.out, &e, shape)?;
    eprintln!(
        "encoded {} prompt(s) in {:.2} s -> {}",
        prompts.len(),
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_log();
    let r = match cli.command {
        Command::Generate {
            out,
            grid,
            dense,
            layers,
            device,
            budget_mib,
            triangles,
            keep_islands,
            lods,
            texture_size,
            no_textures,
            no_face,
            face_input_out,
            face_layers,
            no_back_projection,
            model,
            face_model,
            views,
            picture,
        } => generate(
            out,
            grid,
            dense,
            layers,
            budget_mib,
            MeshOptions {
                triangles,
                keep_islands,
                lods,
                texture_size,
                no_textures,
                no_face,
                face_input_out,
                face_layers,
                no_back_projection,
            },
            Inputs {
                device,
                model,
                face_model,
                views,
                picture,
            },
        ),
        Command::Convert {
            input,
            output,
            stage,
            prompt_embeds,
            config,
            half,
            float32,
            merge_lora,
        } => match stage.as_str() {
            // The S-LRM is float32 unless --half: --float32 asks for what it does anyway.
            "slrm" => convert(input, output, config, half, merge_lora),
            other => {
                use stdgen::nn::diffusion::convert::ConvertPrecision;
                let precision = match (half, float32) {
                    (true, _) => ConvertPrecision::Float16,
                    (false, true) => ConvertPrecision::Float32,
                    (false, false) => ConvertPrecision::Auto,
                };
                diffusion_cli::convert(other, input, output, precision, prompt_embeds)
            }
        },
        Command::Trace {
            model,
            stage,
            guidance,
            eta,
            face_model,
            branch,
            input,
            out,
            grid,
            device,
        } => match stage.as_str() {
            "slrm" => trace(model, face_model, branch, input, out, grid, device),
            other => diffusion_cli::trace(other, model, input, out, guidance, eta, device),
        },
        Command::Devices => devices(),
        Command::Canonicalize {
            model,
            image,
            out,
            size,
            sampler,
            device,
        } => diffusion_cli::canonicalize(model, image, out, size, sampler, device),
        Command::Multiview {
            model,
            image,
            out,
            size,
            levels,
            sampler,
            device,
        } => diffusion_cli::multiview(model, image, out, size, levels, sampler, device),
        Command::Face {
            image,
            classes,
            reference,
            size,
            out,
        } => face(image, classes, reference, size, out),
        Command::RenderViews { out, size, device } => render_views(out, size, device),
        Command::Scheduler { config, steps, eta } => scheduler(config, steps, eta),
        Command::Vae {
            model,
            encode,
            decode,
            out,
            device,
            half,
            float32,
        } => vae(
            model,
            encode,
            decode,
            out,
            device,
            diffusion_cli::weight_precision(half, float32),
        ),
        Command::Clip {
            model,
            image,
            out,
            preprocess,
            trace,
            device,
            half,
            float32,
        } => clip(
            model,
            image,
            out,
            preprocess,
            trace,
            device,
            diffusion_cli::weight_precision(half, float32),
        ),
        Command::TextEmbed(a) => text_embed(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(match e {
                Error::InvalidArgument(_) => 2,
                Error::OverBudget(_) => 3,
                Error::NoDevice(_) => 4,
                _ => 1,
            })
        }
    }
}
