//! The benchmark programs: they print numbers (see BENCHMARKS.md for results, device and date).
//!
//! ```sh
//! cargo run --release --example bench -- extract   # surface extraction of the reference character
//! cargo run --release --example bench -- nn        # matmul and attention kernels, both families
//! cargo run --release --example bench -- model     # the S-LRM forward pass + decoder and extraction
//! cargo run --release --example bench -- mesh      # clean-up, simplification, UV atlas and texture bake of the reference character
//! cargo run --release --example bench -- vae       # the diffusion VAE: tiny encode/decode, conv2d (both families) at full-size VAE and UNet layers
//! cargo run --release --example bench -- face      # CPU front render and face decomposition at 512² and 1024²
//! cargo run --release --example bench -- clip      # the CLIP image encoder: tiny, and ViT-H/14 layers (random weights)
//! cargo run --release --example bench -- unet [--rows N] [--side HxW] [--canon]
//!                                                   # the full-size diffusion UNets per block (random weights), extrapolated
//! ```
//! `--device N|name` picks the device. Environment: `STDGEN_BENCH_SCALE=full` (nn at the released shapes),
//! `STDGEN_BENCH_CONFIG`, `STDGEN_BENCH_WEIGHTS`, `STDGEN_BENCH_RUNS`, `STDGEN_BENCH_STOP=load`,
//! `STDGEN_BENCH_DENSE=0`, `STDGEN_BENCH_C2F=0` (model).

use std::time::Instant;

#[allow(dead_code)]
#[path = "../tests/support/quality.rs"]
mod quality;
use stdgen::gpu::{Budget, DType, DeviceChoice, Gpu, GpuOptions, Tensor};
use stdgen::kernels::attention::{record_attention_kernel, AttnOffsets};
use stdgen::kernels::cpu::attention::{AttnMask, AttnShape};
use stdgen::kernels::matmul::{record_matmul_kernel, MatmulLayout, Residual};
use stdgen::kernels::{Act, KernelFamily};
use stdgen::pipeline::{self, GenerateOptions};
use stdgen::{Error, Result};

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

fn mib(b: u64) -> f64 {
    b as f64 / (1024.0 * 1024.0)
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
        // f16 weight storage (f32 sums) at one transformer shape, beside the f32 weights.
        let dtypes: &[DType] = match name {
            "transformer mlp up" => &[DType::F32, DType::F16],
            _ => &[DType::F32],
        };
        for kernel in [KernelFamily::Tiled, KernelFamily::Broadcast] {
            if !kernel.available(&gpu) {
                continue;
            }
            for &dtype in dtypes {
                let (s, gflops) = bench_matmul(&gpu, kernel, dtype, m, k, n, 2)?;
                let weights = match dtype {
                    DType::F32 => "",
                    DType::F16 => " f16 w",
                };
                println!(
                    "matmul {name:<20} {m}x{k}x{n} {:<9}{weights}: {s:.3} s, {gflops:.2} GFLOP/s",
                    format!("{kernel:?}").to_lowercase()
                );
            }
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
        mask: AttnMask::None,
    };
    for family in [KernelFamily::Tiled, KernelFamily::Broadcast] {
        if !family.available(&gpu) {
            continue;
        }
        let (t, gflops) = bench_attention(&gpu, family, &s, 1)?;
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

/// Times `iters` dispatches of an `[m, k] x [n, k]ᵀ` matmul (bias, no activation) on zeroed data with
/// GPU timestamps, after one warm-up submission (lavapipe compiles at the first dispatch), with the weights
/// stored as `dtype`. Returns the seconds per matmul and GFLOP/s (2 m n k flops each).
fn bench_matmul(
    gpu: &Gpu,
    kernel: KernelFamily,
    dtype: DType,
    m: usize,
    k: usize,
    n: usize,
    iters: u32,
) -> Result<(f64, f64)> {
    let budget = Budget::new(u64::MAX);
    let x = Tensor::new(gpu, &budget, "bench matmul x", &[m, k])?;
    let w = match dtype {
        DType::F32 => Tensor::new(gpu, &budget, "bench matmul w", &[n, k])?,
        DType::F16 => {
            Tensor::from_slice_f16(gpu, &budget, "bench matmul w", &[n, k], &vec![0.0; n * k])?
        }
    };
    let b = Tensor::new(gpu, &budget, "bench matmul bias", &[n])?;
    let y = Tensor::new(gpu, &budget, "bench matmul y", &[m, n])?;
    // Zeros rather than whatever the allocator left: denormal or NaN garbage can change the timing.
    for t in [&x, &w, &b] {
        let mut rec = gpu.record("bench matmul clear");
        rec.fill(&t.buf, 0);
        rec.submit()?;
    }
    let mut rec = gpu.record("bench matmul warm-up");
    record_matmul_kernel(
        &mut rec,
        kernel,
        &x.buf,
        &w.buf,
        Some(&b.buf),
        Residual::None,
        Act::None,
        &y.buf,
        &MatmulLayout::dense(m, k, n),
    )?;
    rec.submit()?;
    let iters = iters.max(1);
    let start = std::time::Instant::now();
    let mut rec = gpu.record("bench matmul");
    for _ in 0..iters {
        record_matmul_kernel(
            &mut rec,
            kernel,
            &x.buf,
            &w.buf,
            Some(&b.buf),
            Residual::None,
            Act::None,
            &y.buf,
            &MatmulLayout::dense(m, k, n),
        )?;
    }
    let t = rec.submit()?;
    let wall = start.elapsed().as_secs_f64();
    // Without timestamps (a device may lack them) fall back to the wall clock of the submission.
    let total = if t.total_ns > 0 {
        t.total_ns as f64 * 1e-9
    } else {
        wall
    };
    let secs = total / iters as f64;
    let flops = 2.0 * m as f64 * n as f64 * k as f64;
    Ok((secs, flops / secs.max(1e-12) * 1e-9))
}

/// Times `iters` self-attention-shaped calls (separate contiguous q, k, v of `batch x lq|lk x heads*dh`) with
/// GPU timestamps after one warm-up. Returns seconds per call and GFLOP/s counting `4 lq lk dh` per head
/// and sequence (the two matrix products; exp and the softmax bookkeeping are not counted).
fn bench_attention(
    gpu: &Gpu,
    family: KernelFamily,
    s: &AttnShape,
    iters: u32,
) -> Result<(f64, f64)> {
    let budget = Budget::new(u64::MAX);
    let e = s.heads * s.head_dim;
    let s = AttnShape {
        q_stride: e,
        kv_stride: e,
        ..*s
    };
    let q = Tensor::new(gpu, &budget, "bench attention q", &[s.batch, s.lq, e])?;
    let k = Tensor::new(gpu, &budget, "bench attention k", &[s.batch, s.lk, e])?;
    let v = Tensor::new(gpu, &budget, "bench attention v", &[s.batch, s.lk, e])?;
    let out = Tensor::new(gpu, &budget, "bench attention out", &[s.batch, s.lq, e])?;
    for t in [&q, &k, &v] {
        let mut rec = gpu.record("bench attention clear");
        rec.fill(&t.buf, 0);
        rec.submit()?;
    }
    let mut rec = gpu.record("bench attention warm-up");
    let o = AttnOffsets {
        q_off: 0,
        k_off: 0,
        v_off: 0,
        o_off: 0,
        o_stride: e,
    };
    record_attention_kernel(&mut rec, family, &q.buf, &k.buf, &v.buf, &out.buf, &s, &o)?;
    rec.submit()?;
    let iters = iters.max(1);
    let start = std::time::Instant::now();
    let mut rec = gpu.record("bench attention");
    for _ in 0..iters {
        record_attention_kernel(&mut rec, family, &q.buf, &k.buf, &v.buf, &out.buf, &s, &o)?;
    }
    let t = rec.submit()?;
    let wall = start.elapsed().as_secs_f64();
    // Without timestamps (a device may lack them) fall back to the wall clock of the submission.
    let total = if t.total_ns > 0 {
        t.total_ns as f64 * 1e-9
    } else {
        wall
    };
    let secs = total / iters as f64;
    let flops = 4.0 * (s.batch * s.heads) as f64 * s.lq as f64 * s.lk as f64 * s.head_dim as f64;
    Ok((secs, flops / secs.max(1e-12) * 1e-9))
}

/// Clean-up and simplification of the reference character at the default grid: triangles, components,
/// time, meshoptimizer's error and the Chamfer distance of each simplified layer to its full mesh.
fn bench_mesh(device: Option<String>) -> Result<()> {
    let gpu = open_gpu(&device)?;
    println!("device: {} ({})", gpu.info().name, gpu.info().device_type);
    let full = pipeline::generate_reference(&gpu, &GenerateOptions::default(), &mut |_, _| true)?;
    let opts = GenerateOptions {
        triangles: pipeline::TriangleBudget::game(),
        ..Default::default()
    };
    let game = pipeline::generate_reference(&gpu, &opts, &mut |_, _| true)?;
    let stage = |c: &pipeline::Character, n: &str| {
        c.stats
            .stages
            .iter()
            .find(|s| s.name == n)
            .map_or(0.0, |s| s.wall_s)
    };
    println!(
        "clean-up {:.3} s, simplify (game budgets) {:.3} s, for {} layers",
        stage(&game, "clean-up"),
        stage(&game, "simplify"),
        game.layers.len()
    );
    println!(
        "{:<6} {:>9} {:>9} {:>13} {:>9} {:>10} {:>10} {:>8}",
        "layer", "raw tris", "clean", "components", "game", "mo error", "chamfer", "F1@1vox"
    );
    let voxel = 2.1 / 384.0;
    for (f, g) in full.layers.iter().zip(&game.layers) {
        let a = quality::sample_mesh_surface(&f.mesh.positions, &f.mesh.indices, 100_000, 1);
        let b = quality::sample_mesh_surface(&g.mesh.positions, &g.mesh.indices, 100_000, 2);
        let d = quality::chamfer_f1(&b, &a, voxel);
        println!(
            "{:<6} {:>9} {:>9} {:>6} -> {:<4} {:>9} {:>10.2e} {:>10.5} {:>8.4}",
            g.layer.name(),
            f.mesh.n_triangles() + f.clean.triangles_removed,
            f.mesh.n_triangles(),
            f.clean.components_before,
            f.clean.components_after,
            g.mesh.n_triangles(),
            g.simplified.error,
            d.chamfer,
            d.f1
        );
    }
    println!("(chamfer: mean of both directions over 1e5 samples each; two samplings of one surface are ~0.0018 apart)");

    // The UV atlas of each game-budget layer, at the texture sizes (STDGEN_BENCH_TEXTURE, default 1024 and
    // 2048) and chart options (STDGEN_BENCH_CHART_ANGLE, STDGEN_BENCH_AREA_DISTORTION) asked for.
    let sizes: Vec<u32> = std::env::var("STDGEN_BENCH_TEXTURE")
        .unwrap_or_else(|_| "1024,2048".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let env_f32 = |k: &str, d: f32| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let defaults = stdgen::mesh::atlas::AtlasOptions::default();
    println!(
        "{:<6} {:>7} {:>8} {:>7} {:>8} {:>7} {:>18} {:>8}",
        "layer", "texture", "tris", "charts", "util", "L2", "vertices", "time"
    );
    for &texture_size in &sizes {
        let a = stdgen::mesh::atlas::AtlasOptions {
            texture_size,
            max_chart_angle: env_f32("STDGEN_BENCH_CHART_ANGLE", defaults.max_chart_angle),
            max_area_distortion: env_f32(
                "STDGEN_BENCH_AREA_DISTORTION",
                defaults.max_area_distortion,
            ),
            ..defaults
        };
        for g in &game.layers {
            let (_, st) = stdgen::mesh::atlas::unwrap(&g.mesh, &a)?;
            println!(
                "{:<6} {:>7} {:>8} {:>7} {:>8.3} {:>7.3} {:>8} -> {:<8} {:>7.2}s",
                g.layer.name(),
                texture_size,
                g.mesh.n_triangles(),
                st.charts,
                st.utilisation,
                st.stretch,
                st.vertices_before,
                st.vertices_after,
                st.time_s
            );
        }
    }
    println!(
        "(padding {} texels, chart angle {}, area distortion {}; utilisation over the square texture)",
        defaults.padding_texels,
        env_f32("STDGEN_BENCH_CHART_ANGLE", defaults.max_chart_angle),
        env_f32("STDGEN_BENCH_AREA_DISTORTION", defaults.max_area_distortion)
    );

    bench_lods(&gpu, &full)?;

    // The texture bake: the whole pipeline at the game budgets with baked textures (STDGEN_BENCH_BAKE,
    // default 1024 texels), time per stage and per layer.
    let bake_size = std::env::var("STDGEN_BENCH_BAKE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(pipeline::bake::DEFAULT_TEXTURE_SIZE);
    let opts = GenerateOptions {
        triangles: pipeline::TriangleBudget::game(),
        textures: Some(pipeline::bake::TextureOptions {
            size: bake_size,
            ..Default::default()
        }),
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let baked = pipeline::generate_reference(&gpu, &opts, &mut |_, _| true)?;
    println!(
        "bake at {bake_size}x{bake_size}, game budgets: whole pipeline {:.2} s",
        t0.elapsed().as_secs_f64()
    );
    for st in &baked.stats.stages {
        println!("  stage {:<10} {:>8.3} s", st.name, st.wall_s);
    }
    for l in &baked.layers {
        if let Some(t) = &l.textures {
            let s = &t.stats;
            println!(
                "  {:<6} covered {:>8} gutter {:>8} push-pull {:>8} converged {:>5.1}% mean step {:.2} voxels, {} field evals, {:.2} s",
                l.layer.name(),
                s.covered,
                s.gutter,
                s.filled,
                100.0 * s.converged as f64 / (s.covered + s.gutter).max(1) as f64,
                s.mean_step_voxels,
                s.field_evals,
                s.time_s
            );
        }
    }
    Ok(())
}

/// Levels of detail of the game-budget layers with a 1024 UV atlas (ratios 1/2, 1/4, 1/8), for both seam
/// treatments: triangles, time, meshoptimizer's error, and Chamfer / Hausdorff distance (1e5 samples
/// each way) of every level to the full mesh.
fn bench_lods(gpu: &Gpu, full: &pipeline::Character) -> Result<()> {
    use stdgen::mesh::lod::{build_lods, LodSeams};
    let ratios = stdgen::mesh::lod::halving_ratios(3);
    let opts = GenerateOptions {
        triangles: pipeline::TriangleBudget::game(),
        atlas: Some(stdgen::mesh::atlas::AtlasOptions::default()),
        lods: ratios.clone(),
        ..Default::default()
    };
    let c = pipeline::generate_reference(gpu, &opts, &mut |_, _| true)?;
    let voxel = 2.1 / 384.0;
    println!(
        "{:<6} {:>5} {:>4} {:>7} {:>9} {:>10} {:>11} {:>8}",
        "layer", "seams", "lod", "tris", "mo error", "chamfer", "hausdorff", "time"
    );
    for (f, l) in full.layers.iter().zip(&c.layers) {
        let a = quality::sample_mesh_surface(&f.mesh.positions, &f.mesh.indices, 100_000, 1);
        let ta = quality::KdTree::new(&a);
        let measure = |indices: &[u32], seed: u64| {
            let b = quality::sample_mesh_surface(&l.mesh.positions, indices, 100_000, seed);
            let d = quality::chamfer_f1(&b, &a, voxel);
            let tb = quality::KdTree::new(&b);
            let h = b
                .iter()
                .map(|&q| ta.nearest_distance(q))
                .chain(a.iter().map(|&q| tb.nearest_distance(q)))
                .fold(0.0, f64::max);
            (d.chamfer, h)
        };
        let (c0, h0) = measure(&l.mesh.indices, 2);
        println!(
            "{:<6} {:>5} {:>4} {:>7} {:>9.2e} {:>10.5} {:>11.5} {:>7.3}s",
            l.layer.name(),
            "-",
            0,
            l.mesh.n_triangles(),
            l.simplified.error,
            c0,
            h0,
            0.0
        );
        let locked = build_lods(&l.mesh, &ratios, LodSeams::Lock)?;
        for (seams, levels) in [("slide", &l.lods), ("lock", &locked)] {
            for (k, d) in levels.iter().enumerate() {
                let (ch, h) = measure(&d.indices, 3 + k as u64);
                println!(
                    "{:<6} {:>5} {:>4} {:>7} {:>9.2e} {:>10.5} {:>11.5} {:>7.3}s",
                    l.layer.name(),
                    seams,
                    k + 1,
                    d.n_triangles(),
                    d.error,
                    ch,
                    h,
                    d.time_s
                );
            }
        }
    }
    println!("(distances to the full mesh in metres; a fine voxel is {voxel:.5}; two samplings of one surface are ~0.0018 apart)");
    Ok(())
}

/// Multiply-add FLOPs (2 per MAC) of every convolution of the VAE `cfg` for one `h x w` image: the encoder
/// (down to `h/f x w/f`) and the decoder (from there back up), counted from the same walk as the network.
fn vae_conv_flops(cfg: &stdgen::nn::diffusion::VaeConfig, h: usize, w: usize) -> (f64, f64) {
    let conv =
        |cin: usize, cout: usize, k: usize, hw: usize| 2.0 * (cin * cout * k * k * hw) as f64;
    let resnet = |cin: usize, cout: usize, hw: usize| {
        conv(cin, cout, 3, hw)
            + conv(cout, cout, 3, hw)
            + if cin != cout {
                conv(cin, cout, 1, hw)
            } else {
                0.0
            }
    };
    let boc = &cfg.block_out_channels;
    let last = *boc.last().unwrap();
    let lat = cfg.latent_channels;
    let mid = |c: usize, hw: usize| {
        2.0 * resnet(c, c, hw) + 4.0 * conv(c, c, 1, hw) + 4.0 * (hw * hw * c) as f64
    };
    let mut hw = h * w;
    let mut enc = conv(cfg.in_channels, boc[0], 3, hw);
    let mut cin = boc[0];
    for (i, &c) in boc.iter().enumerate() {
        for j in 0..cfg.layers_per_block {
            enc += resnet(if j == 0 { cin } else { c }, c, hw);
        }
        if i + 1 < boc.len() {
            hw /= 4;
            enc += conv(c, c, 3, hw);
        }
        cin = c;
    }
    enc += mid(last, hw) + conv(last, 2 * lat, 3, hw) + conv(2 * lat, 2 * lat, 1, hw);
    let mut dec = conv(lat, lat, 1, hw) + conv(lat, last, 3, hw) + mid(last, hw);
    let mut prev = last;
    for (i, &c) in boc.iter().rev().enumerate() {
        for j in 0..=cfg.layers_per_block {
            dec += resnet(if j == 0 { prev } else { c }, c, hw);
        }
        if i + 1 < boc.len() {
            hw *= 4;
            dec += conv(c, c, 3, hw);
        }
        prev = c;
    }
    dec += conv(boc[0], cfg.out_channels, 3, hw);
    (enc, dec)
}

/// The diffusion VAE: encode and decode with the tiny golden VAE (the condition image, and the 12 views the
/// multi-view pipeline decodes), then the conv2d kernels (both families) at the full-size VAE's latent-level
/// layer and the UNet's deepest one, and an extrapolation of the full-size encode/decode from the device
/// family's rate (marked as such).
fn bench_vae(device: Option<String>) -> Result<()> {
    use stdgen::kernels::conv2d::{conv2d_kernel, Conv2dShape};
    use stdgen::nn::diffusion::vae::{ForwardStats, Vae, VaeConfig, STAGE_DECODE, STAGE_ENCODE};
    let gpu = open_gpu(&device)?;
    let runs: usize = std::env::var("STDGEN_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden/mv_tiny/vae");
    let t0 = Instant::now();
    let vae = Vae::load(&gpu, &dir)?;
    println!(
        "tiny VAE {:?}: load {:.1} ms",
        vae.config().block_out_channels,
        t0.elapsed().as_secs_f64() * 1e3
    );
    let f = vae.config().downscale();
    let gpu_ms = |s: &ForwardStats, stage: &str| {
        s.stages
            .iter()
            .filter(|x| x.0 == stage)
            .map(|x| x.1.total_ns as f64 * 1e-6)
            .sum::<f64>()
    };
    for &(n, h, w) in &[(1usize, 128usize, 64usize), (12, 128, 64)] {
        let img: Vec<f32> = (0..n * 3 * h * w)
            .map(|i| ((i * 7919) % 2001) as f32 / 1000.0 - 1.0)
            .collect();
        let lat: Vec<f32> = (0..n * 4 * (h / f) * (w / f))
            .map(|i| ((i * 104729) % 2001) as f32 / 5000.0 - 0.2)
            .collect();
        for r in 0..runs {
            let mut se = ForwardStats::default();
            let t = Instant::now();
            vae.encode_timed(&img, [n, 3, h, w], None, &mut se)?;
            let enc = t.elapsed().as_secs_f64() * 1e3;
            let mut sd = ForwardStats::default();
            let t = Instant::now();
            vae.decode_timed(&lat, [n, 4, h / f, w / f], None, &mut sd)?;
            let dec = t.elapsed().as_secs_f64() * 1e3;
            println!(
                "tiny n={n} {h}x{w} run {r}: encode {enc:.1} ms wall ({:.1} ms GPU), decode {dec:.1} ms wall ({:.1} ms GPU)",
                gpu_ms(&se, STAGE_ENCODE),
                gpu_ms(&sd, STAGE_DECODE)
            );
            if r + 1 == runs {
                for (stage, t) in se.stages.iter().chain(&sd.stages) {
                    for (k, d, ns) in &t.kernels {
                        println!(
                            "   {stage}: {k:14} {d:4} dispatches {:8.2} ms",
                            *ns as f64 * 1e-6
                        );
                    }
                }
            }
        }
    }
    // The full-size VAE (stdgen_diffusion_full layout.json) is not run end to end here (its top-level
    // feature maps exceed lavapipe's 128 MiB storage binding); the conv2d kernel's rate at its latent-level
    // layer gives the extrapolation.
    let full = VaeConfig::from_json(
        r#"{"_class_name": "AutoencoderKL", "block_out_channels": [128, 256, 512, 512], "layers_per_block": 2,
            "norm_num_groups": 32, "latent_channels": 4, "in_channels": 3, "out_channels": 3,
            "scaling_factor": 0.18215}"#,
        "full-size VAE config",
    )?;
    // The 512-channel 3x3 conv of the full-size mid block / first up block, on a quarter of the 128x72
    // latent map to keep the run short on CPU drivers, through both kernel families; the same GEMM through
    // the tiled matmul in the same run shows what the implicit im2col gather costs. Then the UNet's deepest
    // convolution (1280 -> 1280 3x3 on the 8x8 map of one multi-view object's 12 rows at 64x64 latents).
    let (lh, lw) = (64usize, 36usize);
    let b = Budget::new(u64::MAX);
    let families: Vec<KernelFamily> = [KernelFamily::Tiled, KernelFamily::Broadcast]
        .into_iter()
        .filter(|f| f.available(&gpu))
        .collect();
    let default_family = KernelFamily::for_device(&gpu);
    let mut rate = 0.0;
    for (n, c, ch, cw) in [(1usize, 512usize, lh, lw), (12, 1280, 8, 8)] {
        let s = Conv2dShape::nchw(n, c, ch, cw, c, 3, 1, 1);
        let x = Tensor::new(&gpu, &b, "bench conv x", &[n, c, ch, cw])?;
        let wt = Tensor::new(&gpu, &b, "bench conv w", &[c, c, 3, 3])?;
        let bias = Tensor::new(&gpu, &b, "bench conv b", &[c])?;
        let out = Tensor::new(&gpu, &b, "bench conv out", &[n, c, ch, cw])?;
        for t in [&x, &wt, &bias] {
            let mut rec = gpu.record("bench conv clear");
            rec.fill(&t.buf, 0);
            rec.submit()?;
        }
        let flops = 2.0 * (n * c * c * 9 * ch * cw) as f64;
        for &family in &families {
            // Warm-up (lavapipe compiles a pipeline at its first dispatch) on one image's 8x8 map.
            let warm = Conv2dShape::nchw(1, c, 8, 8, c, 3, 1, 1);
            let xw = Tensor::new(&gpu, &b, "bench conv warm x", &[1, c, 8, 8])?;
            let ow = Tensor::new(&gpu, &b, "bench conv warm out", &[1, c, 8, 8])?;
            let mut rec = gpu.record("bench conv clear");
            rec.fill(&xw.buf, 0);
            rec.submit()?;
            let mut rec = gpu.record("bench conv warm-up");
            conv2d_kernel(&mut rec, family, &xw, &wt, Some(&bias), None, &warm, &ow)?;
            rec.submit()?;
            let mut rec = gpu.record("bench conv");
            conv2d_kernel(&mut rec, family, &x, &wt, Some(&bias), None, &s, &out)?;
            let t = Instant::now();
            let tm = rec.submit()?;
            let wall = t.elapsed().as_secs_f64();
            let secs = if tm.total_ns > 0 {
                tm.total_ns as f64 * 1e-9
            } else {
                wall
            };
            let kernel = tm.kernels.first().map_or("?", |k| k.0);
            println!(
                "conv2d {n} x {c}->{c} 3x3 at {ch}x{cw} ({family:?}, {kernel}): {:.1} GFLOP in {:.2} s = {:.2} GFLOP/s",
                flops * 1e-9,
                secs,
                flops / secs * 1e-9
            );
            if c == 512 && family == default_family {
                rate = flops / secs;
            }
        }
    }
    let flops = 2.0 * (512 * 512 * 9 * lh * lw) as f64;
    let (m, k) = (lh * lw, 512 * 9);
    let xm = Tensor::new(&gpu, &b, "bench gemm x", &[m, k])?;
    let wm = Tensor::new(&gpu, &b, "bench gemm w", &[512, k])?;
    let ym = Tensor::new(&gpu, &b, "bench gemm y", &[m, 512])?;
    let mut rec = gpu.record("bench gemm clear");
    rec.fill(&xm.buf, 0);
    rec.fill(&wm.buf, 0);
    rec.submit()?;
    let l = MatmulLayout::dense(m, k, 512);
    let mut rec = gpu.record("bench gemm warm-up");
    record_matmul_kernel(
        &mut rec,
        KernelFamily::Tiled,
        &xm.buf,
        &wm.buf,
        None,
        Residual::None,
        Act::None,
        &ym.buf,
        &MatmulLayout::dense(64, k, 512),
    )?;
    rec.submit()?;
    let mut rec = gpu.record("bench gemm");
    record_matmul_kernel(
        &mut rec,
        KernelFamily::Tiled,
        &xm.buf,
        &wm.buf,
        None,
        Residual::None,
        Act::None,
        &ym.buf,
        &l,
    )?;
    let t = Instant::now();
    let tm = rec.submit()?;
    let gsecs = if tm.total_ns > 0 {
        tm.total_ns as f64 * 1e-9
    } else {
        t.elapsed().as_secs_f64()
    };
    println!(
        "the same GEMM ({m}x{k} . {k}x512) through matmul (tiled): {:.2} s = {:.2} GFLOP/s",
        gsecs,
        flops / gsecs * 1e-9
    );
    let (ih, iw) = (1024, 576);
    let (enc, dec) = vae_conv_flops(&full, ih, iw);
    println!(
        "full-size VAE at {ih}x{iw} (EXTRAPOLATED from the {default_family:?} conv2d rate above; convolutions and attention only): \
         encode {:.0} GFLOP ~ {:.0} s, decode {:.0} GFLOP ~ {:.0} s per image",
        enc * 1e-9,
        enc / rate,
        dec * 1e-9,
        dec / rate
    );
    Ok(())
}

/// The reference character's face rendered on the CPU and decomposed into its layers, at 512² and 1024²
/// (median of `STDGEN_BENCH_RUNS` decompositions, default 5).
fn bench_face() -> Result<()> {
    use stdgen::face::{decompose, FaceInput, FaceOutcome};
    use stdgen::field::render::{reference_face_camera, render, TraceOptions};
    let runs: usize = std::env::var("STDGEN_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5)
        .max(1);
    let field = stdgen::field::ReferenceCharacter::new();
    for size in [512u32, 1024] {
        let cam = reference_face_camera(size)?;
        let t = Instant::now();
        let r = render(&field, &cam, &TraceOptions::default())?;
        let t_render = t.elapsed().as_secs_f64();
        let mut times = Vec::new();
        let mut eyes = 0;
        for _ in 0..runs {
            let t = Instant::now();
            let out = decompose(&FaceInput {
                width: size,
                height: size,
                rgba: &r.rgba,
                classes: Some(&r.classes),
                projection: Some((cam.pixel_to_model(), &r.depth)),
            })?;
            times.push(t.elapsed().as_secs_f64());
            if let FaceOutcome::Layers(l) = out {
                eyes = l.gaze.eyes.len();
            }
        }
        times.sort_by(f64::total_cmp);
        println!(
            "face {size}x{size}: CPU render {:.3} s, decomposition median {:.3} s (min {:.3}, {runs} runs), {eyes} eyes",
            t_render,
            times[runs / 2],
            times[0]
        );
    }
    Ok(())
}

/// Writes an `image_encoder/` folder with the ViT-H/14 shapes of the released encoder (hidden 1280, 16 heads
/// of 80, MLP 5120, patch 14 at 224, projection 1024) but `layers` layers, random float16 weights.
fn vit_h_folder(layers: usize) -> Result<std::path::PathBuf> {
    use safetensors::tensor::{Dtype, TensorView};
    use stdgen::nn::diffusion::ClipConfig;
    let dir =
        std::env::temp_dir().join(format!("stdgen-bench-clip-{}-{layers}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(dir.display(), e))?;
    let config = format!(
        r#"{{"model_type": "clip_vision_model", "hidden_act": "gelu", "hidden_size": 1280,
            "intermediate_size": 5120, "num_attention_heads": 16, "num_hidden_layers": {layers},
            "patch_size": 14, "image_size": 224, "projection_dim": 1024, "layer_norm_eps": 1e-5}}"#
    );
    let cfg = ClipConfig::from_json(&config, "ViT-H/14 bench config")?;
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut data: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (k, shape) in cfg.expected_layout() {
        let n: usize = shape.iter().product();
        let norm_weight = k.ends_with("norm1.weight")
            || k.ends_with("norm2.weight")
            || k.ends_with("layrnorm.weight")
            || k.ends_with("layernorm.weight");
        let mut bytes = Vec::with_capacity(2 * n);
        for _ in 0..n {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            let v = if norm_weight { 1.0 + 0.1 * u } else { 0.04 * u };
            bytes.extend_from_slice(&half::f16::from_f32(v).to_le_bytes());
        }
        data.push((k, shape, bytes));
    }
    let views: Vec<(String, TensorView)> = data
        .iter()
        .map(|(k, s, b)| {
            TensorView::new(Dtype::F16, s.clone(), b)
                .map(|v| (k.clone(), v))
                .map_err(|e| Error::internal(format!("{k}: {e}")))
        })
        .collect::<Result<_>>()?;
    let bytes = safetensors::serialize(views, None)
        .map_err(|e| Error::internal(format!("bench weights: {e}")))?;
    let w = dir.join("model.safetensors");
    std::fs::write(&w, bytes).map_err(|e| Error::io(w.display(), e))?;
    let c = dir.join("config.json");
    std::fs::write(&c, config).map_err(|e| Error::io(c.display(), e))?;
    Ok(dir)
}

fn bench_clip(device: Option<String>) -> Result<()> {
    use stdgen::nn::diffusion::clip::{ForwardStats, STAGE};
    use stdgen::nn::diffusion::ClipVision;
    let gpu = open_gpu(&device)?;
    let runs: usize = std::env::var("STDGEN_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let gpu_ms = |s: &ForwardStats| {
        s.stages
            .iter()
            .filter(|x| x.0 == STAGE)
            .map(|x| x.1.total_ns as f64 * 1e-6)
            .sum::<f64>()
    };
    let pixels: Vec<f32> = (0..3 * 224 * 224)
        .map(|i| ((i * 7919) % 2001) as f32 / 1000.0 - 1.0)
        .collect();
    let tiny = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/golden/mv_tiny/image_encoder");
    let t0 = Instant::now();
    let clip = ClipVision::load(&gpu, &tiny)?;
    println!(
        "tiny CLIP (hidden {}, {} layers, patch {}): load {:.1} ms",
        clip.config().hidden_size,
        clip.config().num_hidden_layers,
        clip.config().patch_size,
        t0.elapsed().as_secs_f64() * 1e3
    );
    for r in 0..runs {
        let mut st = ForwardStats::default();
        let t = Instant::now();
        clip.forward_timed(&pixels, 1, None, &mut st)?;
        println!(
            "tiny run {r}: {:.1} ms wall ({:.1} ms GPU)",
            t.elapsed().as_secs_f64() * 1e3,
            gpu_ms(&st)
        );
    }
    // ViT-H/14 (the released encoder: 32 layers, 632 M parameters) does not fit lavapipe's memory as f32
    // with random weights in a short run; one- and two-layer towers of its exact shapes give the embedding +
    // head time and the per-layer time, extrapolated to 32 layers.
    let mut best = [f64::INFINITY; 2];
    for (i, layers) in [1usize, 2].into_iter().enumerate() {
        let dir = vit_h_folder(layers)?;
        let clip = ClipVision::load(&gpu, &dir);
        let _ = std::fs::remove_dir_all(&dir);
        let clip = clip?;
        for r in 0..runs {
            let mut st = ForwardStats::default();
            let t = Instant::now();
            let out = clip.forward_timed(&pixels, 1, None, &mut st)?;
            let wall = t.elapsed().as_secs_f64() * 1e3;
            if out.image_embeds.iter().any(|v| !v.is_finite()) {
                return Err(Error::internal("ViT-H bench: non-finite embeddings"));
            }
            let g = gpu_ms(&st);
            best[i] = best[i].min(if g > 0.0 { g } else { wall });
            println!(
                "ViT-H/14 shapes, {layers} layer(s), run {r}: {wall:.1} ms wall ({g:.1} ms GPU)"
            );
            if r + 1 == runs && layers == 2 {
                for (stage, t) in &st.stages {
                    for (k, d, ns) in &t.kernels {
                        println!(
                            "   {stage}: {k:14} {d:4} dispatches {:8.2} ms",
                            *ns as f64 * 1e-6
                        );
                    }
                }
            }
        }
    }
    let layer = best[1] - best[0];
    println!(
        "ViT-H/14 full tower (EXTRAPOLATED: embed+head {:.0} ms + 32 x {layer:.0} ms per layer): {:.2} s per image",
        best[0] - layer,
        (best[0] - layer + 32.0 * layer) * 1e-3
    );
    Ok(())
}

/// Which UNet forward the FLOP model walks.
#[derive(Clone, Copy, PartialEq)]
enum UNetRun {
    /// The multi-view UNet (joint + row-wise + cross attention, pose).
    Multiview,
    /// The canonicalization reference UNet (plain self-attention, stops after the last `LN1 x`).
    CanonRef,
    /// The canonicalization main UNet (keys/values over `cat(LN1 x, reference)`).
    CanonMain,
}

/// FLOPs the recorders declare ([`stdgen::gpu::Recorder::count_flops`]: conv2d, matmul, attention) per
/// stage of one UNet forward of `n` rows at `h x w` with `ctx_len` context tokens, as (stage, attention,
/// everything else), walked like `UNet::forward`. The bench checks it against the counted FLOPs at the
/// measured size and uses it to extrapolate to sizes it cannot run.
fn unet_flops(
    cfg: &stdgen::nn::diffusion::UNetConfig,
    what: UNetRun,
    n: usize,
    h: usize,
    w: usize,
    ctx_len: usize,
) -> Vec<(&'static str, f64, f64)> {
    use stdgen::nn::diffusion::unet::*;
    let f = |x: usize| x as f64;
    let boc = &cfg.block_out_channels;
    let levels = boc.len();
    let td = cfg.time_dim();
    let (nf, cross, v) = (f(n), f(cfg.cross_attention_dim), f(cfg.num_views));
    let conv = |cin: usize, cout: usize, k: usize, hw: usize| 2.0 * nf * f(cout * hw * cin * k * k);
    let resnet = |cin: usize, cout: usize, hw: usize| {
        conv(cin, cout, 3, hw)
            + 2.0 * nf * f(td * cout)
            + 2.0 * nf * f(cout * hw)
            + if cin != cout {
                conv(cin, cout, 1, hw)
            } else {
                0.0
            }
            + conv(cout, cout, 3, hw)
    };
    // (attention, other) of one transformer at `hh x ww` with `c` channels; `tail` false: the reference
    // UNet's last one (proj_in only).
    let transformer = |c: usize, hh: usize, ww: usize, tail: bool| -> (f64, f64) {
        let hw = f(hh * ww);
        let c = f(c);
        let lin = |rows: f64, i: f64, o: f64| 2.0 * rows * i * o;
        let mut other = conv(c as usize, c as usize, 1, hh * ww);
        if !tail {
            return (0.0, other);
        }
        let rows = nf * hw;
        let mut attn = 0.0;
        // attn1: q, k|v, out.
        other += lin(rows, c, c) + lin(rows, c, c);
        match what {
            UNetRun::Multiview => {
                other += lin(rows, c, 2.0 * c);
                attn += 4.0 * (2.0 * hw) * (2.0 * hw) * c * (nf / 2.0);
                // attn_mv, row-wise: (n / v) h batches of v w tokens.
                other += 2.0 * lin(rows, c, c) + lin(rows, c, 2.0 * c);
                attn += 4.0 * (v * f(ww)) * (v * f(ww)) * c * (nf / v) * f(hh);
            }
            UNetRun::CanonRef => {
                other += lin(rows, c, 2.0 * c);
                attn += 4.0 * hw * hw * c * nf;
            }
            UNetRun::CanonMain => {
                other += lin(2.0 * rows, c, 2.0 * c);
                attn += 4.0 * hw * (2.0 * hw) * c * nf;
            }
        }
        // attn2 over the context, GEGLU, proj_out.
        other += 2.0 * lin(rows, c, c) + lin(nf * f(ctx_len), cross, 2.0 * c);
        attn += 4.0 * hw * f(ctx_len) * c * nf;
        other += lin(rows, c, 8.0 * c) + lin(rows, 4.0 * c, c) + lin(rows, c, c);
        (attn, other)
    };
    let mut st = Vec::new();
    let mut emb = 2.0 * nf * f(boc[0] * td) + 2.0 * nf * f(td * td);
    if what == UNetRun::Multiview {
        emb += 2.0 * nf * f(cfg.class_input.unwrap_or(0) * td) + 2.0 * nf * f(td * td);
    }
    st.push((STAGE_EMBED, 0.0, emb));
    st.push((STAGE_CONV_IN, 0.0, conv(cfg.in_channels, boc[0], 3, h * w)));
    let (mut hh, mut ww) = (h, w);
    let mut cin = boc[0];
    for (i, &c) in boc.iter().enumerate() {
        let (mut a, mut o) = (0.0, 0.0);
        for j in 0..cfg.layers_per_block {
            o += resnet(if j == 0 { cin } else { c }, c, hh * ww);
            if cfg.down_attention[i] {
                let t = transformer(c, hh, ww, true);
                a += t.0;
                o += t.1;
            }
        }
        if i + 1 < levels {
            hh /= 2;
            ww /= 2;
            o += conv(c, c, 3, hh * ww);
        }
        st.push((STAGE_DOWN[i], a, o));
        cin = c;
    }
    let last = boc[levels - 1];
    let t = transformer(last, hh, ww, true);
    st.push((STAGE_MID, t.0, t.1 + 2.0 * resnet(last, last, hh * ww)));
    if what == UNetRun::Multiview {
        let half = nf / 2.0;
        let rh = 1280.0;
        let reg = 2.0 * half * f(2 * last) * rh
            + f(cfg.num_regress_blocks) * 2.0 * (2.0 * half * rh * rh)
            + 2.0 * half * rh;
        let objects = half / v;
        let cam =
            2.0 * objects * f(cfg.camera_input.unwrap_or(0) * td) + 2.0 * objects * f(td * td);
        st.push((
            STAGE_POSE,
            0.0,
            2.0 * nf * f(last * hh * ww) + 2.0 * reg + cam,
        ));
    }
    for (i, &stage) in STAGE_UP.iter().enumerate().take(levels) {
        let (_, ins, out) = cfg.up_channels(i);
        let (mut a, mut o) = (0.0, 0.0);
        for (j, &ci) in ins.iter().enumerate() {
            o += resnet(ci, out, hh * ww);
            if cfg.up_attention[i] {
                let tail = !(what == UNetRun::CanonRef && i + 1 == levels && j + 1 == ins.len());
                let t = transformer(out, hh, ww, tail);
                a += t.0;
                o += t.1;
            }
        }
        if i + 1 < levels {
            hh *= 2;
            ww *= 2;
            o += conv(out, out, 3, hh * ww);
        }
        st.push((stage, a, o));
    }
    if what != UNetRun::CanonRef {
        st.push((STAGE_OUT, 0.0, conv(boc[0], cfg.out_channels, 3, h * w)));
    }
    st
}

/// Device bytes of the weights per stage of `cfg`'s layout: (stage, f32 bytes, bytes with the conv and
/// linear weights (tensors of 2+ axes) in f16).
fn unet_weight_bytes(
    cfg: &stdgen::nn::diffusion::UNetConfig,
    reference: bool,
) -> Vec<(&'static str, u64, u64)> {
    use stdgen::nn::diffusion::unet::*;
    let regress = if cfg.num_views > 1 { 1280 } else { 0 };
    let mut out: Vec<(&'static str, u64, u64)> = Vec::new();
    // The reference UNet stops after its last transformer's LN1: that transformer's tail is not loaded.
    let levels = cfg.block_out_channels.len();
    let last_tr = format!(
        "up_blocks.{}.attentions.{}.",
        levels - 1,
        cfg.layers_per_block
    );
    let kept = ["norm.", "proj_in.", "transformer_blocks.0.norm1."];
    for (key, shape) in cfg.expected_layout(regress) {
        if reference {
            if let Some(rest) = key.strip_prefix(&last_tr) {
                if !kept.iter().any(|k| rest.starts_with(k)) {
                    continue;
                }
            }
        }
        let idx = |p: &str| {
            key.strip_prefix(p)
                .and_then(|r| r.split('.').next())
                .and_then(|i| i.parse::<usize>().ok())
                .unwrap_or(0)
        };
        let stage = if key.starts_with("conv_in") {
            STAGE_CONV_IN
        } else if key.starts_with("time_embedding") || key.starts_with("class_embedding") {
            if cfg.num_views == 1 && key.starts_with("class") {
                continue; // not loaded: canonical UNets run without class labels
            }
            STAGE_EMBED
        } else if key.starts_with("camera_embedding") && cfg.num_views == 1 {
            continue; // canonical: unused at inference, not loaded
        } else if key.starts_with("down_blocks.") {
            STAGE_DOWN[idx("down_blocks.")]
        } else if key.starts_with("mid_block") {
            STAGE_MID
        } else if key.starts_with("up_blocks.") {
            STAGE_UP[idx("up_blocks.")]
        } else if key.starts_with("conv_norm_out") || key.starts_with("conv_out") {
            if reference {
                continue;
            }
            STAGE_OUT
        } else {
            STAGE_POSE
        };
        let b32 = 4 * shape.iter().product::<usize>() as u64;
        let b16 = if shape.len() >= 2 { b32 / 2 } else { b32 };
        match out.iter_mut().find(|s| s.0 == stage) {
            Some(s) => {
                s.1 += b32;
                s.2 += b16;
            }
            None => out.push((stage, b32, b16)),
        }
    }
    out
}

/// The full-size config of the released multi-view UNet or the canonicalization UNets
/// (stdgen_diffusion_full/README.md), from the tiny golden config's keys with the full sizes.
fn full_unet_config(multiview: bool) -> Result<stdgen::nn::diffusion::UNetConfig> {
    let rel = if multiview {
        "tests/data/golden/mv_tiny/unet/config.json"
    } else {
        "tests/data/golden/canon_tiny/unet/config.json"
    };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(path.display(), e))?;
    let mut v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::format(format!("{}: {e}", path.display())))?;
    let o = v
        .as_object_mut()
        .ok_or_else(|| Error::format(format!("{}: not a JSON object", path.display())))?;
    o.insert(
        "block_out_channels".into(),
        serde_json::json!([320, 640, 1280, 1280]),
    );
    o.insert(
        "attention_head_dim".into(),
        serde_json::json!([5, 10, 20, 20]),
    );
    o.insert("layers_per_block".into(), serde_json::json!(2));
    o.insert("cross_attention_dim".into(), serde_json::json!(1024));
    o.insert("norm_num_groups".into(), serde_json::json!(32));
    if multiview {
        o.insert("in_channels".into(), serde_json::json!(8));
        o.insert(
            "projection_class_embeddings_input_dim".into(),
            serde_json::json!(2048),
        );
    } else {
        o.insert("in_channels".into(), serde_json::json!(4));
    }
    stdgen::nn::diffusion::UNetConfig::from_json(&v.to_string(), "full-size UNet config")
}

/// One measured forward: per-stage GPU ns and counted FLOPs (attention kernels, all), the peak of the
/// activations' device memory.
struct UNetMeasure {
    rows: usize,
    h: usize,
    w: usize,
    stages: Vec<(&'static str, u64, u64, u64, u64)>,
    peak_act: u64,
    wall: f64,
}

#[allow(clippy::too_many_arguments)]
fn unet_measure(
    gpu: &Gpu,
    unet: &stdgen::nn::diffusion::UNet,
    mode: &stdgen::nn::diffusion::RefMode<'_>,
    rows: usize,
    h: usize,
    w: usize,
    ctx_len: usize,
    reference_out: Option<&mut Vec<Tensor>>,
) -> Result<UNetMeasure> {
    use stdgen::nn::diffusion::unet::ForwardStats;
    use stdgen::nn::diffusion::UNetInput;
    let cfg = unet.config();
    let sample: Vec<f32> = (0..rows * cfg.in_channels * h * w)
        .map(|i| ((i * 7919) % 2001) as f32 / 1000.0 - 1.0)
        .collect();
    let context: Vec<f32> = (0..rows * ctx_len * cfg.cross_attention_dim)
        .map(|i| ((i * 104729) % 2001) as f32 / 2000.0 - 0.5)
        .collect();
    let labels: Vec<f32> = (0..rows * cfg.class_input.unwrap_or(0))
        .map(|i| ((i * 31) % 17) as f32 / 17.0)
        .collect();
    let mut st = ForwardStats::default();
    gpu.memory().reset_peak();
    let before = gpu.memory().current();
    let t = Instant::now();
    let out = unet.forward_timed(
        &UNetInput {
            sample: &sample,
            shape: [rows, cfg.in_channels, h, w],
            timestep: 500.0,
            context: &context,
            context_len: ctx_len,
            class_labels: (cfg.num_views > 1).then_some(labels.as_slice()),
        },
        mode,
        None,
        &mut st,
    )?;
    let wall = t.elapsed().as_secs_f64();
    let peak_act = gpu.memory().peak().saturating_sub(before);
    if out.sample.iter().chain(&out.pose).any(|v| !v.is_finite()) {
        return Err(Error::internal("UNet bench: non-finite output"));
    }
    if let Some(r) = reference_out {
        *r = out.reference;
    }
    let stages = st
        .stages
        .iter()
        .map(|(s, t)| {
            let attn_ns = t
                .kernels
                .iter()
                .filter(|k| k.0.starts_with("attention"))
                .map(|k| k.2)
                .sum();
            let attn_fl = t
                .flops
                .iter()
                .filter(|k| k.0.starts_with("attention"))
                .map(|k| k.1)
                .sum();
            let fl = t.flops.iter().map(|k| k.1).sum();
            (*s, t.total_ns, attn_ns, fl, attn_fl)
        })
        .collect();
    Ok(UNetMeasure {
        rows,
        h,
        w,
        stages,
        peak_act,
        wall,
    })
}

/// Prints the per-stage table of `m` and returns the forward's time extrapolated to `rows x th x tw`
/// (seconds): per stage, attention time scaled by the model's attention FLOPs ratio, everything else by
/// the other FLOPs' ratio.
#[allow(clippy::too_many_arguments)]
fn unet_report(
    cfg: &stdgen::nn::diffusion::UNetConfig,
    what: UNetRun,
    m: &UNetMeasure,
    ctx_len: usize,
    target: (usize, usize, usize),
    weights: &[(&'static str, u64, u64)],
) -> Result<f64> {
    let model = unet_flops(cfg, what, m.rows, m.h, m.w, ctx_len);
    let big = unet_flops(cfg, what, target.0, target.1, target.2, ctx_len);
    println!(
        "| stage | GPU s | GFLOP | GFLOP/s | attention s / GFLOP | weights f32 / f16 MiB | **extrapolated** s at {} x {}x{} |",
        target.0, target.1, target.2
    );
    println!("|---|---|---|---|---|---|---|");
    let (mut total, mut total_big, mut total_fl) = (0.0, 0.0, 0.0);
    let mut mismatch = Vec::new();
    for &(stage, ns, attn_ns, fl, attn_fl) in &m.stages {
        let Some(&(_, ma, mo)) = model.iter().find(|x| x.0 == stage) else {
            return Err(Error::internal(format!(
                "UNet bench: no FLOP model for stage {stage}"
            )));
        };
        let &(_, ba, bo) = big
            .iter()
            .find(|x| x.0 == stage)
            .unwrap_or(&(stage, 0.0, 0.0));
        // The model must reproduce what the recorders counted, or the extrapolation means nothing: a
        // mismatch is printed and fails the run after the table.
        let counted = fl as f64;
        let off = |a: f64, b: f64| (a - b).abs() > 1e-6 * b.max(1.0);
        if off(ma + mo, counted) || off(ma, attn_fl as f64) {
            mismatch.push(format!(
                "{stage}: model {:.6e} (attention {ma:.6e}), counted {counted:.6e} (attention {attn_fl})",
                ma + mo
            ));
        }
        let s = ns as f64 * 1e-9;
        let sa = attn_ns as f64 * 1e-9;
        let so = s - sa;
        let ext =
            if ma > 0.0 { sa * ba / ma } else { 0.0 } + if mo > 0.0 { so * bo / mo } else { 0.0 };
        let (w32, w16) = weights
            .iter()
            .find(|x| x.0 == stage)
            .map(|x| (x.1, x.2))
            .unwrap_or((0, 0));
        println!(
            "| {stage} | {s:.2} | {:.2} | {:.2} | {sa:.2} / {:.2} | {:.1} / {:.1} | {ext:.0} |",
            counted * 1e-9,
            if s > 0.0 { counted * 1e-9 / s } else { 0.0 },
            ma * 1e-9,
            mib(w32),
            mib(w16)
        );
        total += s;
        total_big += ext;
        total_fl += counted;
    }
    let (w32, w16): (u64, u64) = weights.iter().fold((0, 0), |a, x| (a.0 + x.1, a.1 + x.2));
    let big_fl: f64 = big.iter().map(|x| x.1 + x.2).sum();
    println!(
        "| **total** | {total:.2} ({:.2} wall) | {:.1} | {:.2} | | {:.1} / {:.1} | **{total_big:.0}** ({:.0} GFLOP) |",
        m.wall,
        total_fl * 1e-9,
        total_fl * 1e-9 / total,
        mib(w32),
        mib(w16),
        big_fl * 1e-9
    );
    let tokens = |r: usize, h: usize, w: usize| (r * h * w) as f64;
    println!(
        "peak activation memory of this forward: {:.1} MiB; **extrapolated** (x rows x tokens) to {} x {}x{}: {:.0} MiB",
        mib(m.peak_act),
        target.0,
        target.1,
        target.2,
        mib(m.peak_act) * tokens(target.0, target.1, target.2) / tokens(m.rows, m.h, m.w)
    );
    if !mismatch.is_empty() {
        return Err(Error::internal(format!(
            "UNet bench: the FLOP model does not reproduce the counted FLOPs: {}",
            mismatch.join("; ")
        )));
    }
    println!("FLOP model = counted FLOPs in every stage (attention and total, within 1e-6)");
    Ok(total_big)
}

/// The full-size diffusion UNets with random weights (`UNet::random`): one forward per measured size with
/// GPU time, counted FLOPs and weights per block, peak activation memory, and the extrapolation (by a FLOP
/// model checked against the counted FLOPs) to the released sizes and runs. `rows`/`side` pick the size
/// (multi-view rows a multiple of 12: normal + colour x 6 views); by default one object (12 rows) at 16x8
/// for the multi-view UNet, the released batch of 2 at 16x16 for canonicalization (`canon`).
fn bench_unet(
    device: Option<String>,
    rows: Option<usize>,
    side: Option<(usize, usize)>,
    canon: bool,
) -> Result<()> {
    use stdgen::nn::diffusion::{RefMode, UNet, UNetRole};
    let gpu = open_gpu(&device)?;
    println!("device: {}", gpu.info().name);
    let sizes: Vec<(usize, usize, usize)> = match (rows, side) {
        (None, None) if canon => vec![(2, 16, 16)],
        // ~10 minutes on lavapipe (2 vCPUs): the smallest multi-view batch (one object) at a small latent.
        (None, None) => vec![(12, 16, 8)],
        (r, s) => {
            let (h, w) = s.unwrap_or((16, 8));
            vec![(r.unwrap_or(if canon { 2 } else { 24 }), h, w)]
        }
    };
    if !canon {
        let cfg = full_unet_config(true)?;
        let t = Instant::now();
        let unet = UNet::random(&gpu, &cfg, UNetRole::Full, 1)?;
        println!(
            "multi-view UNet {:?}, heads {:?}, random f32 weights: {:.1} MiB on the device, built in {:.1} s",
            cfg.block_out_channels,
            cfg.heads,
            mib(unet.weight_bytes()),
            t.elapsed().as_secs_f64()
        );
        let weights = unet_weight_bytes(&cfg, false);
        let target = (24, 128, 72);
        for &(n, h, w) in &sizes {
            let m = unet_measure(&gpu, &unet, &RefMode::None, n, h, w, 77, None)?;
            println!(
                "\n### multi-view UNet forward, {n} rows at {h}x{w} latents (context 77 tokens)\n"
            );
            let one = unet_report(&cfg, UNetRun::Multiview, &m, 77, target, &weights)?;
            println!(
                "released multi-view run (**extrapolated**: 40 DDIM steps x 3 levels of one {} x {}x{} forward): {:.0} s = {:.1} h",
                target.0, target.1, target.2, 120.0 * one, 120.0 * one / 3600.0
            );
        }
        let c = 320usize;
        let ff = (24 * 128 * 72 * 8 * c * 4) as u64;
        println!(
            "largest single buffer at 24 x 128x72 (the top level's GEGLU projection [24*9216, 2560] f32): {:.0} MiB, \
             this device binds at most {:.0} MiB",
            mib(ff),
            mib(gpu.max_binding_bytes())
        );
        return Ok(());
    }
    let cfg = full_unet_config(false)?;
    let t = Instant::now();
    let reference = UNet::random(&gpu, &cfg, UNetRole::Reference, 2)?;
    let main = UNet::random(&gpu, &cfg, UNetRole::Full, 3)?;
    println!(
        "canonicalization UNets {:?}, random f32 weights: reference {:.1} MiB + main {:.1} MiB, built in {:.1} s",
        cfg.block_out_channels,
        mib(reference.weight_bytes()),
        mib(main.weight_bytes()),
        t.elapsed().as_secs_f64()
    );
    let target = (2, 128, 80);
    for &(n, h, w) in &sizes {
        let mut stored = Vec::new();
        let mr = unet_measure(
            &gpu,
            &reference,
            &RefMode::Write,
            n,
            h,
            w,
            77,
            Some(&mut stored),
        )?;
        println!(
            "\n### canonicalization reference UNet, {n} rows at {h}x{w} (context 77 tokens)\n"
        );
        let r = unet_report(
            &cfg,
            UNetRun::CanonRef,
            &mr,
            77,
            target,
            &unet_weight_bytes(&cfg, true),
        )?;
        let mm = unet_measure(&gpu, &main, &RefMode::Read(&stored), n, h, w, 1, None)?;
        println!("\n### canonicalization main UNet, {n} rows at {h}x{w} (context 1 token, reference keys)\n");
        let mt = unet_report(
            &cfg,
            UNetRun::CanonMain,
            &mm,
            1,
            target,
            &unet_weight_bytes(&cfg, false),
        )?;
        println!(
            "released canonicalization (**extrapolated**: 40 steps x (reference + main) at {} x {}x{}): {:.0} s = {:.1} h",
            target.0, target.1, target.2, 40.0 * (r + mt), 40.0 * (r + mt) / 3600.0
        );
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut what = None;
    let mut device = None;
    let (mut rows, mut side, mut canon) = (None, None, false);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--device" => device = it.next().cloned(),
            "--rows" => match it.next().and_then(|v| v.parse::<usize>().ok()) {
                Some(n) if n > 0 => rows = Some(n),
                _ => {
                    eprintln!("--rows needs a positive integer");
                    return std::process::ExitCode::from(2);
                }
            },
            "--side" => {
                let hw = it.next().and_then(|v| {
                    let (h, w) = v.split_once('x')?;
                    Some((h.parse::<usize>().ok()?, w.parse::<usize>().ok()?))
                });
                match hw {
                    Some((h, w)) if h > 0 && w > 0 => side = Some((h, w)),
                    _ => {
                        eprintln!("--side needs HxW (latent rows x columns), e.g. 32x16");
                        return std::process::ExitCode::from(2);
                    }
                }
            }
            "--canon" => canon = true,
            w if what.is_none() => what = Some(w.to_string()),
            other => {
                eprintln!("unexpected argument '{other}'");
                return std::process::ExitCode::from(2);
            }
        }
    }
    stdgen::log::set_sink(
        stdgen::log::Level::Info,
        Some(Box::new(|level, msg| {
            eprintln!("[{}] {msg}", format!("{level:?}").to_lowercase())
        })),
    );
    let r = match what.as_deref() {
        Some("extract") => bench_extract(device),
        Some("nn") => bench_nn(device),
        Some("model") => bench_model(device),
        Some("mesh") => bench_mesh(device),
        Some("vae") => bench_vae(device),
        Some("face") => bench_face(),
        Some("clip") => bench_clip(device),
        Some("unet") => bench_unet(device, rows, side, canon),
        other => Err(Error::invalid(format!(
            "benchmark {other:?}: give one of extract, nn, model, mesh, vae, face, clip, unet"
        ))),
    };
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(1)
        }
    }
}
