//! The sparse lattice split across storage bindings (`extract::split`): the split plan covers every
//! neighbour a kernel reads, a device that binds less than the lattice (a binding cap, as on lavapipe and
//! mobile GPUs) gives the bit-identical mesh in several chunks, and caps too small for one brick are refused
//! with a message naming the sizes.

mod support;

use std::path::{Path, PathBuf};
use stdgen::extract::split::{neighbour_reach, plan, Chunk};
use stdgen::extract::Stage;
use stdgen::extract::{extract, ExtractOptions, Extraction};
use stdgen::field::reference::ReferenceCharacter;
use stdgen::field::{FieldSample, GridSpec, Layer};
use stdgen::gpu::{Gpu, GpuOptions};
use stdgen::pipeline::{self, GenerateOptions};
use stdgen::Error;
use support::golden_path;
use support::gpu::{test_gpu, with_gpu, Rng};

const BRICK_BYTES: u64 = 512 * 16;

/// Active neighbours (26-neighbourhood) of brick `b` on a lattice of `nb` bricks, as slots.
fn neighbour_slots(b: u32, nb: [u32; 3], slot_of: &[u32]) -> Vec<u64> {
    let (bx, by, bz) = (b / (nb[1] * nb[2]), (b / nb[2]) % nb[1], b % nb[2]);
    let mut out = Vec::new();
    for dx in -1i64..=1 {
        for dy in -1i64..=1 {
            for dz in -1i64..=1 {
                let (x, y, z) = (bx as i64 + dx, by as i64 + dy, bz as i64 + dz);
                if x < 0
                    || y < 0
                    || z < 0
                    || x >= nb[0] as i64
                    || y >= nb[1] as i64
                    || z >= nb[2] as i64
                {
                    continue;
                }
                let n = ((x * nb[1] as i64 + y) * nb[2] as i64 + z) as usize;
                if slot_of[n] != u32::MAX {
                    out.push(u64::from(slot_of[n]));
                }
            }
        }
    }
    out
}

#[test]
fn split_plan_windows_cover_every_neighbour_and_fit_the_binding() {
    let mut rng = Rng(0x5b1);
    for nb in [[5u32, 6, 7], [9, 4, 13], [3, 3, 3]] {
        let total = nb.iter().product::<u32>();
        for density in [0.3f32, 0.71, 1.0] {
            let active: Vec<u32> = (0..total)
                .filter(|_| rng.uniform(0.0, 1.0) < density)
                .collect();
            let mut slot_of = vec![u32::MAX; total as usize];
            for (s, &b) in active.iter().enumerate() {
                slot_of[b as usize] = s as u32;
            }
            let n = active.len() as u64;
            // Everything fits: one chunk, the whole array.
            let one = plan(&active, nb, n * BRICK_BYTES).unwrap();
            assert_eq!(
                one,
                vec![Chunk {
                    first: 0,
                    end: n,
                    win_first: 0,
                    win_end: n
                }]
            );
            let reach = neighbour_reach(nb);
            let min_window = active
                .iter()
                .map(|&b| {
                    active
                        .iter()
                        .filter(|&&o| u64::from(o.abs_diff(b)) <= reach)
                        .count() as u64
                })
                .max()
                .unwrap_or(0);
            for max_bricks in [min_window, min_window + 3, n.saturating_sub(1)] {
                if max_bricks < min_window || max_bricks >= n {
                    continue;
                }
                // An odd byte count: the window must round down to whole bricks.
                let cap = max_bricks * BRICK_BYTES + 4095;
                let chunks = plan(&active, nb, cap).unwrap();
                assert!(chunks.len() >= 2, "{nb:?} {density}: {chunks:?}");
                let mut next = 0;
                for c in &chunks {
                    assert_eq!(c.first, next, "chunks partition the bricks: {chunks:?}");
                    assert!(c.end > c.first);
                    next = c.end;
                    assert!(c.window_bricks() <= max_bricks, "{c:?} over {max_bricks}");
                    assert!(c.win_first <= c.first && c.win_end >= c.end, "{c:?}");
                    for s in c.first..c.end {
                        for ns in neighbour_slots(active[s as usize], nb, &slot_of) {
                            assert!(
                                (c.win_first..c.win_end).contains(&ns),
                                "{nb:?}: neighbour slot {ns} of slot {s} outside {c:?}"
                            );
                        }
                    }
                }
                assert_eq!(next, n);
            }
            if n > 0 && min_window > 1 {
                let e = plan(&active, nb, (min_window - 1) * BRICK_BYTES).unwrap_err();
                assert!(matches!(e, Error::OverBudget(_)), "{e}");
                assert!(e.message().contains("binds at most"), "{e}");
            }
        }
    }
}

fn options(res: [u32; 3]) -> ExtractOptions {
    let mut o = ExtractOptions::new(GridSpec::stdgen(res));
    o.layers = Layer::ALL.to_vec();
    o
}

fn run(gpu: &Gpu, opts: &ExtractOptions) -> stdgen::Result<Extraction> {
    extract(gpu, &ReferenceCharacter::default(), opts, &mut |_, _| true)
}

fn capped(cap: u64) -> Gpu {
    Gpu::new_with_binding_cap(
        &GpuOptions {
            validation: Some(true),
            ..Default::default()
        },
        Some(cap),
    )
    .unwrap()
}

fn bits<const N: usize>(a: &[[f32; N]]) -> Vec<[u32; N]> {
    a.iter().map(|v| v.map(f32::to_bits)).collect()
}

/// Asserts two extractions are bit-identical, layer by layer; returns the triangle count.
fn assert_bit_identical(a: &Extraction, b: &Extraction) -> usize {
    assert_eq!(a.layers.len(), b.layers.len());
    let mut tris = 0;
    for (x, y) in a.layers.iter().zip(&b.layers) {
        let name = format!("{:?}", x.layer);
        assert_eq!(x.layer, y.layer);
        assert_eq!(x.empty, y.empty, "{name}");
        assert_eq!(x.mesh.indices, y.mesh.indices, "{name} indices");
        assert_eq!(
            bits(&x.mesh.positions),
            bits(&y.mesh.positions),
            "{name} positions"
        );
        assert_eq!(
            bits(&x.mesh.normals),
            bits(&y.mesh.normals),
            "{name} normals"
        );
        assert_eq!(bits(&x.mesh.colors), bits(&y.mesh.colors), "{name} colours");
        tris += x.mesh.indices.len() / 3;
    }
    tris
}

/// Extracts with `opts` uncapped and with a cap of `percent` % of the active bricks' 16-byte vertex
/// arrays (plus an odd byte count); asserts one chunk, then at least three, and a bit-identical mesh.
fn assert_split_identical(gpu: &Gpu, opts: &ExtractOptions, percent: u64) {
    let whole = run(gpu, opts).unwrap();
    gpu.check_validation().unwrap();
    assert_eq!(whole.stats.lattice_chunks, 1);
    let n = whole.stats.active_bricks;
    let cap = n * BRICK_BYTES * percent / 100 + 1000;
    let gpu_c = capped(cap);
    assert_eq!(gpu_c.max_binding_bytes(), cap);
    let split = run(&gpu_c, opts).unwrap();
    gpu_c.check_validation().unwrap();
    let chunks = split.stats.lattice_chunks;
    eprintln!(
        "{:?} coarse-to-fine {}: {n} active bricks, cap {cap} bytes: {chunks} chunks",
        opts.grid.res, opts.coarse_to_fine
    );
    assert!(
        chunks >= 3,
        "cap {cap} for {n} active bricks gave {chunks} chunks"
    );
    assert_eq!(split.stats.active_bricks, n);
    let tris = assert_bit_identical(&whole, &split);
    assert!(tris > 1000, "{tris} triangles: the comparison says little");
}

#[test]
fn extract_split_across_capped_bindings_is_bit_identical() {
    let Some(gpu) = test_gpu() else { return };
    // Coarse-to-fine: 208 active bricks; each window carries about two x-slabs of neighbours, so 75 % per
    // binding makes 4 chunks.
    assert_split_identical(&gpu, &options([63, 61, 95]), 75);
    // Dense (every brick active) runs the same split.
    let mut dense = options([47, 45, 71]);
    dense.coarse_to_fine = false;
    assert_split_identical(&gpu, &dense, 50);
}

#[test]
fn extract_split_refuses_caps_below_one_brick_with_named_sizes() {
    let opts = options([15, 15, 23]);
    let Some(gpu) = test_gpu() else { return };
    let n = run(&gpu, &opts).unwrap().stats.active_bricks;
    drop(gpu);
    // The level sdf of every active brick fits, but no brick's window of vertex semantics does.
    let cap = n * 512 * 4;
    let gpu_c = capped(cap);
    let e = run(&gpu_c, &opts).unwrap_err();
    assert!(matches!(e, Error::OverBudget(_)), "{e}");
    let m = e.message();
    assert!(
        m.contains("vertex semantics") && m.contains(&format!("binds at most {cap} bytes")),
        "{m}"
    );
    // Not even one brick's field samples: refused by the preflight, before any field work.
    let e = stdgen::extract::preflight(&capped(4096), &opts).unwrap_err();
    assert!(matches!(e, Error::OverBudget(_)), "{e}");
    assert!(
        e.message().contains("field samples") && e.message().contains("binds at most 4096 bytes"),
        "{e}"
    );
    gpu_c.check_validation().unwrap();
}

fn converted_tiny(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let weights = dir.join("tiny.safetensors");
    let cfg = stdgen::nn::config::ModelConfig::from_config_file(
        golden_path("slrm_tiny/config.json").as_ref(),
    )
    .unwrap();
    stdgen::nn::convert::convert(
        golden_path("slrm_tiny/weights.pth").as_ref(),
        &weights,
        &stdgen::nn::convert::ConvertOptions {
            config: Some(cfg),
            ..Default::default()
        },
    )
    .unwrap();
    weights
}

/// Runs the tiny model on grey views with `opts`, counting the network's progress reports.
fn generate_tiny(tag: &str, opts: &GenerateOptions) -> (stdgen::Result<pipeline::Character>, u32) {
    let dir = std::env::temp_dir().join(format!("stdgen-split-{tag}-{}", std::process::id()));
    let weights = converted_tiny(&dir);
    let mut out = None;
    with_gpu(|gpu| {
        let model = pipeline::load_model(gpu, &weights, None).unwrap();
        let s = model.config().input_image_size;
        let views = vec![0.5f32; 6 * 3 * s * s];
        let mut network_steps = 0;
        let r = pipeline::generate_from_views(gpu, &model, &views, opts, &mut |stage, _| {
            network_steps += u32::from(stage == Stage::Network);
            true
        });
        out = Some((r, network_steps));
    });
    let _ = std::fs::remove_dir_all(&dir);
    out.unwrap()
}

#[test]
fn extract_split_budget_below_the_proposal_is_refused_before_the_network_runs() {
    // Coarse-to-fine: what the proposal needs is known from the grid alone.
    let opts = GenerateOptions {
        grid: [128, 128, 192],
        memory_budget: 1 << 20,
        ..Default::default()
    };
    let (r, network_steps) = generate_tiny("budget", &opts);
    let Err(e) = r else {
        panic!("a 1 MiB budget cannot hold the proposal, yet the generation succeeded")
    };
    assert!(matches!(e, Error::OverBudget(_)), "{e}");
    assert!(
        e.message().contains("proposal") && e.message().contains("128x128x192"),
        "{e}"
    );
    assert_eq!(network_steps, 0, "the network ran before the refusal");
}

/// The case: the tiny random-weight model at the default 256x256x384 grid on a device binding 128 MiB
/// (lavapipe) needs its 16-byte vertex arrays split (37549 active bricks, 3 chunks). 39 minutes on lavapipe on
/// the shared 2-core machine with validation (BENCHMARKS.md), so not in the suite:
/// `cargo test --release --test extract_split -- --ignored`.
#[test]
#[ignore]
fn extract_split_tiny_model_at_the_default_grid_runs_on_a_128_mib_binding() {
    let opts = GenerateOptions::default();
    assert_eq!(opts.grid, [256, 256, 384]);
    let t0 = std::time::Instant::now();
    let (r, _) = generate_tiny("full", &opts);
    let c = r.unwrap();
    let st = &c.stats;
    eprintln!(
        "{} of {} bricks active, {} chunks, {:.1} s: {:?}",
        st.active_bricks,
        st.total_bricks,
        st.lattice_chunks,
        t0.elapsed().as_secs_f64(),
        st.stages
            .iter()
            .map(|s| format!("{} {:.1}s", s.name, s.wall_s))
            .collect::<Vec<_>>()
    );
    assert!(st.active_bricks * 512 * 16 > 128 << 20, "{st:?}");
    assert!(st.lattice_chunks >= 2, "{st:?}");
}

/// `STDGEN_MAX_BINDING_BYTES` from the command line: a cap splits a small generation (the stats line says
/// into how many chunks) and writes the GLB; a cap that is no number is refused, naming it.
#[test]
fn extract_split_cli_binding_cap_from_the_environment() {
    let dir = std::env::temp_dir().join(format!("stdgen-split-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("split.glb");
    let generate = |cap: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
            // Vertex colours: the default bake's own 4 MiB bindings would not fit the small cap.
            .args([
                "generate",
                "--no-textures",
                "--dense",
                "--grid",
                "79x77x119",
                "--out",
            ])
            .arg(&out)
            .env("STDGEN_MAX_BINDING_BYTES", cap)
            .output()
            .unwrap()
    };
    let r = generate("12x");
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("STDGEN_MAX_BINDING_BYTES=\"12x\""), "{err}");
    assert!(!out.exists());
    // Dense: 1500 bricks, 12.3 MB of semantics; 3.5 MB holds the 4-byte arrays (3.1 MB), the generation's
    // other bindings and a window of about 430 bricks (each brick's neighbours span 333).
    let r = generate("3500000");
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    let chunks: u64 = err
        .lines()
        .find_map(|l| l.strip_prefix("lattice binding chunks "))
        .unwrap_or_else(|| panic!("no chunk count in:\n{err}"))
        .trim()
        .parse()
        .unwrap();
    assert!(chunks >= 3, "{err}");
    assert!(std::fs::metadata(&out).unwrap().len() > 1000);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The window words of the split kernels against their CPU references on an odd lattice: `scatter_samples`
/// into a window of `vsem`/`vdef`, and `layer_sdf` (level 3, which reads the 6-neighbours' classes) over a
/// middle chunk of bricks with `vsem` bound as the split plan's window. Bit-exact.
#[test]
fn extract_split_windows_of_layer_sdf_and_brick_samples_match_cpu_references() {
    use stdgen::kernels::cpu::lattice::Lattice;
    use stdgen::kernels::lattice::{brick_dims, LatticeBuffers, LatticeParams};
    use stdgen::kernels::{brick_samples, cpu, layer_sdf};
    with_gpu(|gpu| {
        let mut rng = Rng(0x3a1);
        let res = [37u32, 21, 45];
        let grid = GridSpec::stdgen(res);
        let nb = brick_dims(res);
        let n_bricks = nb.iter().product::<u32>();
        let active: Vec<u32> = (0..n_bricks).filter(|b| b % 3 != 1).collect();
        let mut slot_of = vec![u32::MAX; n_bricks as usize];
        for (s, &b) in active.iter().enumerate() {
            slot_of[b as usize] = s as u32;
        }
        let n = active.len() as u64;
        let slots = (n * 512) as usize;
        let axes_host = grid.axis_table();
        let axes = gpu.buffer_from("axes", &axes_host).unwrap();
        let bricks = gpu.buffer_from("bricks", &active).unwrap();
        let brick_slot = gpu.buffer_from("brick slot", &slot_of).unwrap();
        let lb = LatticeBuffers {
            axes: &axes,
            bricks: &bricks,
            brick_slot: &brick_slot,
        };
        let lat = Lattice {
            params: LatticeParams::new(res, nb),
            bricks: &active,
            brick_slot: &slot_of,
            axes: &axes_host,
        };
        // A chunk in the middle of a plan with at least three chunks.
        let chunks = plan(&active, nb, n * BRICK_BYTES * 3 / 4).unwrap();
        assert!(chunks.len() >= 3, "{chunks:?}");
        let c = chunks[1];
        let (w0, wn) = (c.win_first as usize * 512, c.window_bricks() as usize * 512);

        // scatter_samples: the chunk's slots into the window.
        let count = ((c.end - c.first) * 512) as usize;
        let first = c.first as usize * 512;
        let smp: Vec<FieldSample> = (0..count)
            .map(|_| FieldSample {
                sdf: rng.uniform(-0.05, 0.05),
                semantics: [0; 4].map(|_| rng.uniform(0.0, 1.0)),
                rgb: [0.5; 3],
                deformation: [0; 3].map(|_| rng.uniform(-0.01, 0.01)),
                pad: 0.0,
            })
            .collect();
        let mut p = lat.params.items(first as u64, count as u64);
        p.aux0 = w0 as u32;
        let sb = gpu.buffer_from("samples", &smp).unwrap();
        let vsdf = gpu.buffer_from("vsdf", &vec![5.0f32; slots]).unwrap();
        let vsem = gpu.buffer_from("vsem", &vec![[5.0f32; 4]; slots]).unwrap();
        let vdef = gpu.buffer_from("vdef", &vec![[5.0f32; 4]; slots]).unwrap();
        let mut rec = gpu.record("windowed scatter");
        brick_samples::record_scatter_samples(
            &mut rec,
            &p,
            &lb,
            &sb,
            &vsdf,
            vsem.slice(w0 as u64 * 16, wn as u64 * 16).unwrap(),
            vdef.slice(w0 as u64 * 16, wn as u64 * 16).unwrap(),
        )
        .unwrap();
        rec.submit().unwrap();
        let mut ws = vec![5.0f32; slots];
        let mut wm = vec![[5.0f32; 4]; slots];
        let mut wd = vec![[5.0f32; 4]; slots];
        cpu::brick_samples::scatter_samples(
            &lat.with(p),
            &smp,
            &mut ws,
            &mut wm[w0..w0 + wn],
            &mut wd[w0..w0 + wn],
        );
        assert_eq!(vsdf.read::<f32>(0, slots).unwrap(), ws, "scatter sdf");
        assert_eq!(vsem.read::<[f32; 4]>(0, slots).unwrap(), wm, "scatter sem");
        assert_eq!(vdef.read::<[f32; 4]>(0, slots).unwrap(), wd, "scatter def");

        // layer_sdf over the chunk, semantics bound as its window.
        let sdf_h: Vec<f32> = (0..slots).map(|_| rng.uniform(-0.05, 0.05)).collect();
        let sem_h: Vec<[f32; 4]> = (0..slots)
            .map(|_| [0; 4].map(|_| rng.uniform(0.0, 1.0)))
            .collect();
        vsdf.write(0, &sdf_h).unwrap();
        vsem.write(0, &sem_h).unwrap();
        let lsdf = gpu.buffer_from("lsdf", &vec![7.0f32; slots]).unwrap();
        let counters = gpu
            .buffer_from("counters", &[0u32, 0, u32::MAX, 0])
            .unwrap();
        let mut p = lat.params.items(first as u64, count as u64);
        p.level = 3;
        p.aux0 = w0 as u32;
        let mut rec = gpu.record("windowed layer_sdf");
        layer_sdf::record_layer_sdf(
            &mut rec,
            &p,
            &lb,
            &vsdf,
            vsem.slice(w0 as u64 * 16, wn as u64 * 16).unwrap(),
            &lsdf,
            &counters,
        )
        .unwrap();
        rec.submit().unwrap();
        let mut want = vec![7.0f32; slots];
        let mut wc = [0u32, 0, u32::MAX, 0];
        cpu::layer_sdf::layer_sdf(
            &lat.with(p),
            &sdf_h,
            &sem_h[w0..w0 + wn],
            &mut want,
            &mut wc,
        );
        assert_eq!(lsdf.read::<f32>(0, slots).unwrap(), want, "layer_sdf");
        assert_eq!(counters.read::<u32>(0, 4).unwrap(), wc.to_vec(), "counters");
    });
}
