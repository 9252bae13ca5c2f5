//! WGSL kernels against their CPU references over odd sizes, on the GPU with validation on.
//!
//! This file covers `scan`, `proposal` and `brick_samples`. Every other kernel has its own test, named
//! after it (`tests/architecture.rs` checks that each kernel is named by a test):
//! - `matmul`, `matmul_broadcast`, `matmul_broadcast_narrow`, `attention`, `attention_broadcast`:
//!   `tests/nn_kernels_gpu.rs` (both kernel families on tile edges +-1);
//! - `add`, `unary`, `layernorm`, `patch_embed`, `conv_transpose`, `pos_resize`, `triplane_sample`:
//!   `tests/nn_ops_gpu.rs`;
//! - `decoder_out`, `field_points`: `tests/slrm_gpu_golden.rs`;
//! - `layer_sdf`, `flexicubes` (and the extraction graph they form with `proposal` and `brick_samples`):
//!   `tests/extract_cpu_vs_gpu.rs`;
//! - `grid_field`: `tests/golden_grid_gpu.rs`; `reference_character`: `tests/character_gpu.rs`.

mod support;

use stdgen::field::{FieldSample, GridSpec};
use stdgen::gpu::Budget;
use stdgen::kernels::cpu::lattice::Lattice;
use stdgen::kernels::lattice::{
    brick_dims, coarse_dims, LatticeBuffers, LatticeParams, BRICK_VERTS,
};
use stdgen::kernels::{brick_samples, cpu, proposal, scan::Scan};
use support::gpu::{with_gpu, Rng};

/// Sizes: 1, a prime, block size +-1, multi-level and a size needing a third level.
const SCAN_SIZES: &[u64] = &[1, 13, 1023, 1024, 1025, 4099, 1_048_577, 1_200_013];

#[test]
fn scan_matches_cpu_reference_exactly() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let scan = Scan::new(gpu, &budget, *SCAN_SIZES.iter().max().unwrap()).unwrap();
        let mut rng = Rng(7);
        for &n in SCAN_SIZES {
            let values: Vec<u32> = (0..n).map(|_| (rng.next_u64() % 5) as u32).collect();
            let input = gpu.buffer_from("scan input", &values).unwrap();
            // Guard words after the n+1 outputs catch writes past the end.
            let out = gpu.buffer("scan output", (n + 1 + 4) * 4).unwrap();
            out.write(0, &vec![0xDEAD_BEEFu32; n as usize + 5]).unwrap();
            let mut rec = gpu.record("scan test");
            scan.record(&mut rec, &input, &out, n).unwrap();
            rec.submit().unwrap();
            let got: Vec<u32> = out.read(0, n as usize + 5).unwrap();
            let want = cpu::scan::scan(&values);
            assert_eq!(&got[..=n as usize], &want[..], "scan n={n}");
            assert!(
                got[n as usize + 1..].iter().all(|&g| g == 0xDEAD_BEEF),
                "scan n={n} wrote past its output"
            );
        }
    });
}

/// Random samples with sdf around `margin` so both inside and outside flags occur.
fn samples(rng: &mut Rng, n: usize) -> Vec<FieldSample> {
    (0..n)
        .map(|_| FieldSample {
            sdf: rng.uniform(-0.05, 0.05),
            semantics: [
                rng.uniform(0.0, 1.0),
                rng.uniform(0.0, 1.0),
                rng.uniform(0.0, 1.0),
                rng.uniform(0.0, 1.0),
            ],
            rgb: [rng.uniform(0.0, 1.0); 3],
            deformation: [
                rng.uniform(-0.01, 0.01),
                rng.uniform(-0.01, 0.01),
                rng.uniform(-0.01, 0.01),
            ],
            pad: 0.0,
        })
        .collect()
}

/// Odd grids: one brick, a prime per axis, a brick edge +-1 and an anisotropic one.
const GRIDS: &[[u32; 3]] = &[[1, 1, 1], [13, 7, 11], [15, 16, 17], [30, 9, 41]];

#[test]
fn proposal_matches_cpu_reference_exactly() {
    with_gpu(|gpu| {
        let mut rng = Rng(0x9e0);
        for &res in GRIDS {
            let grid = GridSpec::stdgen(res);
            let nb = brick_dims(res);
            let cd = coarse_dims(res);
            let n_coarse = cd.iter().product::<u32>() as usize;
            let n_bricks = nb.iter().product::<u32>() as usize;
            let axes_host = grid.axis_table();
            let axes = gpu.buffer_from("axes", &axes_host).unwrap();
            let mut params = LatticeParams::new(res, nb);
            (params.cres_x, params.cres_y, params.cres_z) = (cd[0], cd[1], cd[2]);
            params.margin = 0.01;
            // coarse_points over a batch that starts inside the range, with a guard word after it.
            let base = (n_coarse / 3) as u64;
            let n = n_coarse as u64 - base;
            let p = params.items(base, n);
            let points = gpu
                .buffer_from("points", &vec![[7.0f32; 4]; n as usize + 1])
                .unwrap();
            let mut rec = gpu.record("coarse_points test");
            proposal::record_coarse_points(&mut rec, &p, &axes, &points).unwrap();
            rec.submit().unwrap();
            let got: Vec<[f32; 4]> = points.read(0, n as usize + 1).unwrap();
            let mut want = vec![[7.0f32; 4]; n as usize + 1];
            cpu::proposal::coarse_points(&p, &axes_host, &mut want);
            assert_eq!(got, want, "coarse_points {res:?} (exact: table lookups)");

            // coarse_inside, then mark_bricks and compact_bricks on the flags.
            let smp = samples(&mut rng, n_coarse);
            let sb = gpu.buffer_from("samples", &smp).unwrap();
            let flags = gpu
                .buffer_from("coarse flags", &vec![0u32; n_coarse])
                .unwrap();
            let all = params.items(0, n_coarse as u64);
            let mut rec = gpu.record("coarse_inside test");
            proposal::record_coarse_inside(&mut rec, &all, &sb, &flags).unwrap();
            rec.submit().unwrap();
            let got_flags: Vec<u32> = flags.read(0, n_coarse).unwrap();
            let mut want_flags = vec![0u32; n_coarse];
            cpu::proposal::coarse_inside(&all, &smp, &mut want_flags);
            assert_eq!(got_flags, want_flags, "coarse_inside {res:?}");
            assert!(want_flags.contains(&1) && want_flags.contains(&0) || n_coarse < 16);

            // Sparse flags so some bricks stay inactive.
            let sparse: Vec<u32> = (0..n_coarse)
                .map(|i| u32::from(rng.next_u64() % 17 == 0 && i % 2 == 0))
                .collect();
            flags.write(0, &sparse).unwrap();
            let bflags = gpu
                .buffer_from("brick flags", &vec![9u32; n_bricks])
                .unwrap();
            let pb = params.items(0, n_bricks as u64);
            let mut rec = gpu.record("mark_bricks test");
            proposal::record_mark_bricks(&mut rec, &pb, &flags, &bflags).unwrap();
            rec.submit().unwrap();
            let got_b: Vec<u32> = bflags.read(0, n_bricks).unwrap();
            let mut want_b = vec![9u32; n_bricks];
            cpu::proposal::mark_bricks(&pb, &sparse, &mut want_b);
            assert_eq!(got_b, want_b, "mark_bricks {res:?}");

            let scan = cpu::scan::scan(&want_b);
            let scan_b = gpu.buffer_from("brick scan", &scan).unwrap();
            let n_active = scan[n_bricks] as usize;
            let bricks = gpu
                .buffer_from("bricks", &vec![0xDEADu32; n_active + 1])
                .unwrap();
            let slot = gpu
                .buffer_from("brick slot", &vec![7u32; n_bricks])
                .unwrap();
            let mut rec = gpu.record("compact_bricks test");
            proposal::record_compact_bricks(&mut rec, &pb, &bflags, &scan_b, &bricks, &slot)
                .unwrap();
            rec.submit().unwrap();
            let mut want_list = vec![0xDEADu32; n_active + 1];
            let mut want_slot = vec![7u32; n_bricks];
            cpu::proposal::compact_bricks(&pb, &want_b, &scan, &mut want_list, &mut want_slot);
            assert_eq!(
                bricks.read::<u32>(0, n_active + 1).unwrap(),
                want_list,
                "compact_bricks list {res:?} (guard word kept)"
            );
            assert_eq!(
                slot.read::<u32>(0, n_bricks).unwrap(),
                want_slot,
                "compact_bricks slots {res:?}"
            );
        }
    });
}

#[test]
fn brick_samples_matches_cpu_reference_exactly() {
    with_gpu(|gpu| {
        let mut rng = Rng(0xb51);
        for &res in GRIDS {
            let grid = GridSpec::stdgen(res);
            let nb = brick_dims(res);
            let n_bricks = nb.iter().product::<u32>();
            // Every other brick active (at least one), in brick order.
            let active: Vec<u32> = (0..n_bricks).filter(|b| b % 2 == 0).collect();
            let mut slot_of = vec![0xffff_ffffu32; n_bricks as usize];
            for (s, &b) in active.iter().enumerate() {
                slot_of[b as usize] = s as u32;
            }
            let slots = active.len() as u64 * BRICK_VERTS;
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
            // A batch from an odd base to the end.
            let base = slots / 3 + 1;
            let n = slots - base;
            let p = lat.params.items(base, n);
            let points = gpu
                .buffer_from("points", &vec![[7.0f32; 4]; n as usize + 1])
                .unwrap();
            let mut rec = gpu.record("brick_points test");
            brick_samples::record_brick_points(&mut rec, &p, &lb, &points).unwrap();
            rec.submit().unwrap();
            let mut want = vec![[7.0f32; 4]; n as usize + 1];
            cpu::brick_samples::brick_points(&lat.with(p), &mut want);
            assert_eq!(
                points.read::<[f32; 4]>(0, n as usize + 1).unwrap(),
                want,
                "brick_points {res:?}"
            );

            let smp = samples(&mut rng, n as usize);
            let sb = gpu.buffer_from("samples", &smp).unwrap();
            let total = slots as usize + 1;
            let vsdf = gpu.buffer_from("vsdf", &vec![5.0f32; total]).unwrap();
            let vsem = gpu.buffer_from("vsem", &vec![[5.0f32; 4]; total]).unwrap();
            let vdef = gpu.buffer_from("vdef", &vec![[5.0f32; 4]; total]).unwrap();
            let mut rec = gpu.record("scatter_samples test");
            brick_samples::record_scatter_samples(
                &mut rec,
                &p,
                &lb,
                &sb,
                &vsdf,
                vsem.all(),
                vdef.all(),
            )
            .unwrap();
            rec.submit().unwrap();
            let (mut ws, mut wm, mut wd) = (
                vec![5.0f32; total],
                vec![[5.0f32; 4]; total],
                vec![[5.0f32; 4]; total],
            );
            cpu::brick_samples::scatter_samples(&lat.with(p), &smp, &mut ws, &mut wm, &mut wd);
            assert_eq!(
                vsdf.read::<f32>(0, total).unwrap(),
                ws,
                "scatter sdf {res:?}"
            );
            assert_eq!(
                vsem.read::<[f32; 4]>(0, total).unwrap(),
                wm,
                "scatter sem {res:?}"
            );
            assert_eq!(
                vdef.read::<[f32; 4]>(0, total).unwrap(),
                wd,
                "scatter def {res:?}"
            );
        }
    });
}
