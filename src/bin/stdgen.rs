//! `stdgen`: the headless command line of the SDK (the same operations as the C ABI).

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use stdgen::gpu::{DeviceChoice, Gpu, GpuOptions};
use stdgen::pipeline::{self, GenerateOptions};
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
        /// S-LRM weights (safetensors from `stdgen convert`); without it the reference character is used.
        #[arg(long)]
        model: Option<PathBuf>,
        /// StdGEN++ face adapter weights (LoRA tensors only), loaded into their own transformer copy.
        #[arg(long)]
        face_model: Option<PathBuf>,
        /// The six input views: one folder holding 0.png ... 5.png, or six image paths in camera order.
        #[arg(long, num_args = 1..)]
        views: Vec<PathBuf>,
    },
    /// Convert a PyTorch checkpoint (.pth state_dict) to stdgen's safetensors weights, checking every tensor
    /// against the model layout. No Python needed.
    Convert {
        /// Input .pth checkpoint.
        input: PathBuf,
        /// Output .safetensors file.
        output: PathBuf,
        /// JSON with the `meshslrm_kwargs` and `vit_config` objects of the model (default: released StdGEN).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Store float16 instead of float32.
        #[arg(long)]
        half: bool,
        /// Merge the LoRA adapter into the weights (W + B A / r) instead of keeping it separate.
        #[arg(long)]
        merge_lora: bool,
    },
    /// Run the model on a safetensors input (`images` [1,6,3,S,S], `cameras` [1,6,16], optional `points`
    /// [1,M,3]) and write the intermediates under the reference run's names (diff against any reference).
    Trace {
        /// Weights (safetensors from `stdgen convert`).
        #[arg(long)]
        model: PathBuf,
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
    /// Benchmarks (programs that print numbers).
    Bench {
        /// What to measure: `extract` (surface extraction) or `nn` (matmul and attention kernels).
        what: String,
        /// Device index or name substring.
        #[arg(long)]
        device: Option<String>,
    },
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
/// Restarts the kernel's peak-RSS counter (Linux `clear_refs` 5) and returns the current RSS.
fn reset_peak_rss() -> Option<u64> {
    std::fs::write("/proc/self/clear_refs", "5").ok()?;
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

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
    eprintln!(
        "peak device memory {:.1} MiB  peak host RSS {}",
        mib(stats.peak_device_bytes),
        peak_rss()
            .map(|b| format!("{:.1} MiB", mib(b)))
            .unwrap_or_else(|| "n/a".into())
    );
}

/// The model inputs of `generate`.
struct Inputs {
    model: Option<PathBuf>,
    face_model: Option<PathBuf>,
    views: Vec<PathBuf>,
}

fn generate(
    out: PathBuf,
    grid: String,
    dense: bool,
    layers: String,
    device: Option<String>,
    budget_mib: u64,
    inputs: Inputs,
) -> Result<()> {
    let opts = GenerateOptions {
        grid: pipeline::parse_grid(&grid)?,
        layers: pipeline::parse_layers(&layers)?,
        coarse_to_fine: !dense,
        memory_budget: budget_mib
            .checked_mul(1 << 20)
            .ok_or_else(|| Error::invalid(format!("--budget-mib {budget_mib} is too large")))?,
    };
    opts.validate()?;
    let view_paths = match inputs.views.as_slice() {
        [] => vec![],
        [dir] if dir.is_dir() => pipeline::views_in_dir(dir)?,
        paths => paths.to_vec(),
    };
    if inputs.model.is_none() && (!view_paths.is_empty() || inputs.face_model.is_some()) {
        return Err(Error::invalid("--views and --face-model need --model"));
    }
    if inputs.model.is_some() && view_paths.is_empty() {
        return Err(Error::invalid(
            "--model needs --views (a folder with 0.png ... 5.png, or six images)",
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
    let c = match &inputs.model {
        None => pipeline::generate_reference(&gpu, &opts, &mut progress)?,
        Some(m) => {
            let model = pipeline::load_model(&gpu, m, inputs.face_model.as_deref())?;
            eprintln!(
                "loaded {} ({:.1} MiB of weights on the device)",
                m.display(),
                mib(model.weight_bytes())
            );
            let views = pipeline::read_views(&view_paths, model.config().input_image_size)?;
            pipeline::generate_from_views(&gpu, &model, &views, &opts, &mut progress)?
        }
    };
    // With STDGEN_VALIDATION=1 a validation message is a failure, and nothing is written.
    gpu.check_validation()?;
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
    }
    print_stats(&c.stats, wall);
    eprintln!("wrote {}", out.display());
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
        println!(
            "{}: {} ({}, Vulkan {}){}",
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

fn bench(what: &str, device: Option<String>) -> Result<()> {
    match what {
        "extract" => bench_extract(device),
        "nn" => bench_nn(device),
        "model" => bench_model(device),
        other => Err(Error::invalid(format!(
            "unknown benchmark '{other}' (known: extract, nn, model)"
        ))),
    }
}

/// Random weights of `cfg` written to a temporary safetensors (uniform with the variance of 1/fan_in;
/// norms 1, biases 0: only speed is measured).
fn random_weights(cfg: &stdgen::nn::config::ModelConfig, path: &std::path::Path) -> Result<()> {
    let mut state = 0x5eed_u64;
    let mut next = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, shape) in cfg.expected_layout() {
        let n: usize = shape.iter().product();
        let fan_in = if shape.len() >= 2 {
            shape[1..].iter().product::<usize>()
        } else {
            1
        };
        let is_norm = name.contains("norm") || name.contains("layernorm");
        let data: Vec<f32> = if name.ends_with(".bias") {
            vec![0.0; n]
        } else if is_norm && shape.len() == 1 {
            vec![1.0; n]
        } else {
            let a = (3.0 / fan_in as f32).sqrt();
            (0..n).map(|_| next() * a).collect()
        };
        tensors.push((name, shape, bytemuck::cast_slice(&data).to_vec()));
    }
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, b)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
        })
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::internal(format!("random weights: {e}")))?;
    let mut meta = std::collections::HashMap::new();
    meta.insert(
        stdgen::nn::config::METADATA_KEY.to_string(),
        cfg.to_json_string(),
    );
    safetensors::serialize_to_file(views, Some(meta), path)
        .map_err(|e| Error::io(path.display(), e))
}

fn bench_model(device: Option<String>) -> Result<()> {
    use stdgen::nn::config::ModelConfig;
    // STDGEN_BENCH_CONFIG=<config.json> (the slrm_tiny format) picks a model; without it the released
    // full-size StdGEN configuration is used, which needs a real GPU (hours on lavapipe).
    let cfg = match std::env::var("STDGEN_BENCH_CONFIG") {
        Ok(p) => ModelConfig::from_config_file(std::path::Path::new(&p))?,
        Err(_) => ModelConfig::stdgen(),
    };
    let gpu = open_gpu(&device)?;
    println!("device: {} ({})", gpu.info().name, gpu.info().device_type);
    let dir = std::env::temp_dir().join(format!("stdgen-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(dir.display(), e))?;
    // STDGEN_BENCH_WEIGHTS=<file>: benchmark that file (e.g. a converted checkpoint; its config wins); if it
    // does not exist yet, the random weights are written there and kept, so a second run measures the load
    // in a process that never held them.
    let kept = std::env::var_os("STDGEN_BENCH_WEIGHTS").map(std::path::PathBuf::from);
    let path = kept
        .clone()
        .unwrap_or_else(|| dir.join("random.safetensors"));
    if kept.is_none() || !path.exists() {
        random_weights(&cfg, &path)?;
    }
    let file_bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    // The generator above held the whole file in memory: restart the high-water mark so the figure
    // below is the load's own.
    let rss_before = reset_peak_rss();
    let t0 = Instant::now();
    let model = pipeline::load_model(&gpu, &path, None)?;
    println!(
        "load: {:.2} s, {:.1} MiB of weights on the device, file {:.1} MiB, host RSS before {} / peak during load {}",
        t0.elapsed().as_secs_f64(),
        mib(model.weight_bytes()),
        mib(file_bytes),
        rss_before.map(|b| format!("{:.1} MiB", mib(b))).unwrap_or_else(|| "n/a".into()),
        peak_rss()
            .map(|b| format!("{:.1} MiB", mib(b)))
            .unwrap_or_else(|| "n/a".into())
    );
    let cfg = model.config().clone();
    // STDGEN_BENCH_STOP=load: only the load (the full-size forward takes long on CPU drivers).
    if std::env::var("STDGEN_BENCH_STOP").is_ok_and(|v| v == "load") {
        let _ = std::fs::remove_dir_all(&dir);
        return Ok(());
    }
    let s = cfg.input_image_size;
    let images: Vec<f32> = (0..6 * 3 * s * s)
        .map(|i| (i % 251) as f32 / 250.0)
        .collect();
    let cameras = stdgen::nn::cameras::input_cameras_flat();
    // STDGEN_BENCH_RUNS: forward passes (default 2: the first includes pipeline creation and shader JIT).
    let runs: usize = std::env::var("STDGEN_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n >= 1)
        .unwrap_or(2);
    for run in 0..runs {
        let mut stats = stdgen::nn::model::ForwardStats::default();
        let t0 = Instant::now();
        let planes = model.forward_timed(
            &images,
            &cameras,
            stdgen::nn::Branch::Main,
            None,
            &mut |_| true,
            &mut stats,
        )?;
        let wall = t0.elapsed().as_secs_f64();
        println!("forward run {run}: wall {wall:.3} s");
        for (stage, t) in &stats.stages {
            let rate = |prefix: &str| {
                t.gflops(prefix)
                    .map(|g| format!("{g:.2}"))
                    .unwrap_or_else(|| "n/a".into())
            };
            println!(
                "  {stage:<12} gpu {:.3} s, {} dispatches; GFLOP/s matmul {} attention {}",
                t.total_ns as f64 * 1e-9,
                t.dispatches,
                rate("matmul"),
                rate("attention")
            );
            let mut k = t.kernels.clone();
            k.sort_by_key(|x| std::cmp::Reverse(x.2));
            for (name, n, ns) in k.iter().take(4) {
                println!(
                    "    {name:<32} {n:>5} dispatches {:.3} s",
                    *ns as f64 * 1e-9
                );
            }
        }
        if run + 1 == runs {
            println!(
                "forward device memory: {:.1} MiB peak ({:.1} MiB of it weights)",
                mib(gpu.memory().peak()),
                mib(model.weight_bytes())
            );
            let field = model.field(planes)?;
            // The decoder + extraction on the model's own grid (dense, as the reference runs it), then
            // coarse-to-fine at the StdGEN++ grid. The random-weight field is no character: its surface (and
            // so the coarse-to-fine active set) is whatever the random decoder makes; the evaluation counts
            // printed say how much work that was. STDGEN_BENCH_DENSE=0 / STDGEN_BENCH_C2F=0 skip a run.
            let on = |var: &str| std::env::var(var).map_or(true, |v| v != "0");
            let model_grid = [
                cfg.grid_res_xy as u32,
                cfg.grid_res_xy as u32,
                cfg.grid_res_z as u32,
            ];
            let mut cases = Vec::new();
            if on("STDGEN_BENCH_DENSE") {
                cases.push((model_grid, false));
            }
            if on("STDGEN_BENCH_C2F") {
                cases.push((pipeline::GenerateOptions::default().grid, true));
            }
            for (grid, coarse_to_fine) in cases {
                let opts = pipeline::GenerateOptions {
                    grid,
                    coarse_to_fine,
                    ..Default::default()
                };
                let t0 = Instant::now();
                let c = pipeline::generate(&gpu, &field, &opts, &mut |_, _| true)?;
                let st: Vec<String> = c
                    .stats
                    .stages
                    .iter()
                    .map(|s| format!("{} {:.2}/{:.2}", s.name, s.wall_s, s.gpu_s))
                    .collect();
                let tris: usize = c.layers.iter().map(|l| l.mesh.indices.len() / 3).sum();
                println!(
                    "decoder + extraction {}x{}x{} ({}): wall {:.2} s [{}], field evals {}, {} triangles in {} layers, device {:.1} MiB",
                    grid[0], grid[1], grid[2],
                    if coarse_to_fine { "coarse-to-fine" } else { "dense" },
                    t0.elapsed().as_secs_f64(), st.join(", "), c.stats.field_evals, tris, c.layers.len(),
                    mib(c.stats.peak_device_bytes)
                );
            }
        }
    }
    println!(
        "peak host RSS {}",
        peak_rss()
            .map(|b| format!("{:.1} MiB", mib(b)))
            .unwrap_or_else(|| "n/a".into())
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn bench_nn(device: Option<String>) -> Result<()> {
    use stdgen::kernels::KernelFamily;
    use stdgen::kernels::{attention, cpu::attention::AttnShape, matmul};
    let gpu = open_gpu(&device)?;
    println!(
        "device: {} ({}); kernel family the model uses: {:?}",
        gpu.info().name,
        gpu.info().device_type,
        KernelFamily::for_device(&gpu)
    );
    // Shapes of the released model: ViT qkv/MLP on 6 x 401 tokens, transformer MLP on 3072 tokens. Set
    // STDGEN_BENCH_SCALE=full for those; the default divides the row counts by 8 so lavapipe finishes.
    let full = std::env::var("STDGEN_BENCH_SCALE").is_ok_and(|v| v == "full");
    let rows = |m: usize| if full { m } else { m.div_ceil(8) };
    for (name, m, k, n) in [
        ("vit mlp up", rows(2406), 768, 3072),
        ("transformer mlp up", rows(3072), 1024, 4096),
        // The decoder's first and hidden layers on one 64K-point batch.
        ("decoder in", rows(65536), 240, 64),
        ("decoder hidden", rows(65536), 64, 64),
    ] {
        for kernel in [KernelFamily::Tiled, KernelFamily::Broadcast] {
            if !kernel.available(&gpu) {
                continue;
            }
            let (s, gflops) = matmul::bench_matmul(&gpu, kernel, m, k, n, 2)?;
            println!(
                "matmul {name:<20} {m}x{k}x{n} {:<9}: {s:.3} s, {gflops:.2} GFLOP/s",
                format!("{kernel:?}").to_lowercase()
            );
        }
    }
    let s = AttnShape {
        batch: 1,
        heads: 16,
        lq: rows(3072),
        lk: 2406,
        head_dim: 64,
        q_stride: 1024,
        kv_stride: 1024,
    };
    for family in [KernelFamily::Tiled, KernelFamily::Broadcast] {
        if !family.available(&gpu) {
            continue;
        }
        let (t, gflops) = attention::bench_attention(&gpu, family, &s, 1)?;
        println!(
            "attention cross 16 heads {}x{} dh 64 {:<9}: {t:.3} s, {gflops:.2} GFLOP/s",
            s.lq,
            s.lk,
            format!("{family:?}").to_lowercase()
        );
    }
    Ok(())
}

fn bench_extract(device: Option<String>) -> Result<()> {
    let gpu = open_gpu(&device)?;
    println!("device: {} ({})", gpu.info().name, gpu.info().device_type);
    let cases: [(&str, [u32; 3], bool); 3] = [
        ("dense 100x100x150", [100, 100, 150], true),
        ("dense 256x256x384", [256, 256, 384], true),
        ("coarse-to-fine 256x256x384", [256, 256, 384], false),
    ];
    println!(
        "{:<28} {:>12} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10}",
        "case", "field evals", "proposal", "field", "extract", "colors", "wall [s]", "device MiB"
    );
    for (name, grid, dense) in cases {
        let opts = GenerateOptions {
            grid,
            coarse_to_fine: !dense,
            ..Default::default()
        };
        let t0 = Instant::now();
        match pipeline::generate_reference(&gpu, &opts, &mut |_, _| true) {
            Ok(c) => {
                let wall = t0.elapsed().as_secs_f64();
                let st = |n: &str| {
                    c.stats
                        .stages
                        .iter()
                        .find(|s| s.name == n)
                        .map(|s| format!("{:.2}/{:.2}", s.wall_s, s.gpu_s))
                        .unwrap_or_else(|| "-".into())
                };
                println!(
                    "{:<28} {:>12} {:>9} {:>9} {:>9} {:>9} {:>10.2} {:>10.1}",
                    name,
                    c.stats.field_evals,
                    st("proposal"),
                    st("field"),
                    st("extract"),
                    st("colors"),
                    wall,
                    mib(c.stats.peak_device_bytes)
                );
                let mut k = c.stats.kernels.kernels.clone();
                k.sort_by_key(|x| std::cmp::Reverse(x.2));
                let top: Vec<String> = k
                    .iter()
                    .take(5)
                    .map(|(n, d, ns)| format!("{n} {:.2} s/{d}", *ns as f64 * 1e-9))
                    .collect();
                println!("{:<28}   slowest kernels: {}", "", top.join(", "));
            }
            Err(e) => println!("{name:<28} refused: {e}"),
        }
    }
    println!("(stage columns: wall/gpu seconds)");
    println!(
        "peak host RSS {}",
        peak_rss()
            .map(|b| format!("{:.1} MiB", mib(b)))
            .unwrap_or_else(|| "n/a".into())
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
            model,
            face_model,
            views,
        } => generate(
            out,
            grid,
            dense,
            layers,
            device,
            budget_mib,
            Inputs {
                model,
                face_model,
                views,
            },
        ),
        Command::Convert {
            input,
            output,
            config,
            half,
            merge_lora,
        } => convert(input, output, config, half, merge_lora),
        Command::Trace {
            model,
            face_model,
            branch,
            input,
            out,
            grid,
            device,
        } => trace(model, face_model, branch, input, out, grid, device),
        Command::Devices => devices(),
        Command::Bench { what, device } => bench(&what, device),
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
