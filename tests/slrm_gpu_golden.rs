//! The GPU graph of the S-LRM against the reference run in `golden/slrm_tiny`, on lavapipe with validation
//! on: every forward intermediate, the GPU triplane field at the golden points and grid, its new kernels
//! against their CPU references, and the five per-level meshes extracted end to end on the GPU.

mod support;

use stdgen::extract::{extract, ExtractOptions};
use stdgen::field::{Field, FieldSample, N_CUBE_WEIGHTS};
use stdgen::field::{GridSpec, Layer};
use stdgen::gpu::Gpu;
use stdgen::kernels::cpu;
use stdgen::kernels::{decoder_out, field_points};
use stdgen::nn::model::{Model, Planes};
use stdgen::nn::{Branch, Trace};
use stdgen::Error;
use support::gpu::{with_gpu, Rng};
use support::meshcmp::{
    assert_matches, check_vertex_colours, compare_meshes, golden_mesh, triangles, Comparison,
};
use support::{
    forward_names, rel_err, tiny_config, tiny_weights, tiny_weights_sdf_shifted, Golden,
    FORCED_CASES,
};

const CASE: &str = "slrm_tiny/case.safetensors";
/// Relative L2 error `||ours - golden||_2 / ||golden||_2` allowed per tensor, as for the CPU graph. Measured
/// on lavapipe (`--nocapture`): worst 6.1e-7 with the broadcast kernels (`tr_layer0_cross_attn`), 6.4e-7 with
/// `STDGEN_KERNELS=tiled` (`tr_layer0_mlp`). 2e-6: about 3x the worst measured.
const REL_TOL: f64 = 2e-6;
/// Largest |colour - golden| (colours in [0, 1], so absolute) at matched vertices of a mesh extracted from
/// the golden planes, whose vertices sit within 2e-6 of the golden ones: measured worst 1.4e-6 (level 1/2),
/// bound 5e-6.
const COLOUR_TOL: f32 = 5e-6;
/// The same for meshes from the images end to end, whose vertices FlexiCubes moves further (up to 6.2e-6
/// with the tiled kernels, see `VERTEX_TOL`): measured worst 3.3e-6 (broadcast kernels), 8.0e-6 (tiled),
/// both level 2; bound 2e-5.
const E2E_COLOUR_TOL: f32 = 2e-5;
/// Relative L2 error of the GPU field's semantics at our own mesh vertices against the golden
/// `*_vertex_semantic` (taken at the golden vertices): measured worst 1.6e-6 on the golden planes (both
/// kernel families); bound 5e-6.
const VERTEX_SEMANTIC_TOL: f64 = 5e-6;
/// The same end to end: measured worst 1.8e-6 (broadcast), 3.6e-6 (tiled); bound 1e-5.
const E2E_VERTEX_SEMANTIC_TOL: f64 = 1e-5;

fn check(name: &str, got: &[f32], want: &[f32]) -> f64 {
    let e = rel_err(name, got, want);
    println!("{name:32} rel err {e:.3e}");
    assert!(e <= REL_TOL, "{name}: rel err {e:.3e} over {REL_TOL}");
    e
}

fn grid() -> GridSpec {
    GridSpec::stdgen([8, 8, 12])
}

fn forward(model: &Model, g: &Golden, trace: Option<&mut Trace>) -> Planes {
    model
        .forward(
            &g.f32("images"),
            &g.f32("cameras"),
            Branch::Main,
            trace,
            &mut |_| true,
        )
        .unwrap()
}

#[test]
fn gpu_forward_intermediates_match_golden() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        let cfg = tiny_config();
        let model = Model::load(gpu, &tiny_weights(), None).unwrap();
        let mut trace = Trace::default();
        let t0 = std::time::Instant::now();
        let planes = forward(&model, &g, Some(&mut trace));
        println!(
            "forward with trace: {:.1} ms",
            t0.elapsed().as_secs_f64() * 1e3
        );
        let t0 = std::time::Instant::now();
        let again = forward(&model, &g, None);
        println!("forward: {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
        let mut worst = 0f64;
        for name in forward_names(&cfg) {
            let t = trace
                .get(&name)
                .unwrap_or_else(|| panic!("{name}: not recorded"));
            assert_eq!(t.shape, g.shape(&name), "{name}: shape");
            worst = worst.max(check(&name, &t.data, &g.f32(&name)));
        }
        println!("worst: {worst:.3e}");
        assert_eq!(planes.download().unwrap(), again.download().unwrap());
    });
}

#[test]
fn gpu_forward_cancels_and_refuses_bad_inputs() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        let w = tiny_weights();
        let model = Model::load(gpu, &w, None).unwrap();
        let (img, cams) = (g.f32("images"), g.f32("cameras"));
        let mut calls = 0;
        let r = model.forward(&img, &cams, Branch::Main, None, &mut |_| {
            calls += 1;
            calls < 2
        });
        assert!(matches!(r, Err(Error::Cancelled)), "{:?}", r.err());
        assert_eq!(calls, 2);
        let none = &mut |_| true;
        let invalid = |r: stdgen::Result<Planes>, needle: &str| {
            let e = r.err().expect("the call must fail");
            assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
            assert!(e.message().contains(needle), "'{needle}' not named: {e}");
        };
        let n = img.len() - 1;
        invalid(
            model.forward(&img[1..], &cams, Branch::Main, None, none),
            &format!(
                "images hold {n} values, expected 6 x 3 x 64 x 64 = {}",
                n + 1
            ),
        );
        invalid(
            model.forward(&img, &cams[1..], Branch::Main, None, none),
            "cameras hold 95 values, expected 6 x 16",
        );
        invalid(
            model.forward(&img, &cams, Branch::Adapter, None, none),
            "adapter",
        );
        // The main file's own LoRA as the adapter reproduces the main branch.
        let both = Model::load(gpu, &w, Some(&w)).unwrap();
        assert!(both.has_adapter() && !model.has_adapter());
        let a = both.forward(&img, &cams, Branch::Main, None, none).unwrap();
        let b = both
            .forward(&img, &cams, Branch::Adapter, None, none)
            .unwrap();
        assert_eq!(a.download().unwrap(), b.download().unwrap());
    });
}

/// Samples of `points` from the field's device path.
fn gpu_samples(gpu: &Gpu, field: &dyn Field, points: &[[f32; 3]]) -> Vec<FieldSample> {
    let p4: Vec<[f32; 4]> = points.iter().map(|p| [p[0], p[1], p[2], 1.0]).collect();
    let pb = gpu.buffer_from("test points", &p4).unwrap();
    let sb = gpu
        .buffer("test samples", (points.len() * 48) as u64)
        .unwrap();
    let dev = field.device(gpu).unwrap();
    let mut rec = gpu.record("test field points");
    dev.record_points(&mut rec, pb.all(), sb.all(), points.len() as u32)
        .unwrap();
    rec.submit().unwrap();
    sb.read(0, points.len()).unwrap()
}

fn gpu_weights(gpu: &Gpu, field: &dyn Field, spec: &GridSpec, cubes: &[u32]) -> Vec<f32> {
    let cb = gpu.buffer_from("test cubes", cubes).unwrap();
    let wb = gpu
        .buffer("test weights", (cubes.len() * 84) as u64)
        .unwrap();
    let dev = field.device(gpu).unwrap();
    let mut rec = gpu.record("test cube weights");
    dev.record_cube_weights(&mut rec, spec, cb.all(), &wb, cubes.len() as u32)
        .unwrap();
    rec.submit().unwrap();
    wb.read(0, cubes.len() * N_CUBE_WEIGHTS).unwrap()
}

#[test]
fn gpu_field_matches_golden_at_points_and_grid() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        let cfg = tiny_config();
        let model = Model::load(gpu, &tiny_weights(), None).unwrap();
        // On the golden planes, so the decoder's error is not the transformer's.
        let planes = Planes::from_host(
            gpu,
            &g.f32("planes"),
            cfg.triplane_dim,
            cfg.triplane_high_res,
        )
        .unwrap();
        let field = model.field(planes).unwrap();
        let s = gpu_samples(gpu, &field, &g.rows::<3>("points"));
        check(
            "points_sdf",
            &s.iter().map(|s| s.sdf).collect::<Vec<_>>(),
            &g.f32("points_sdf"),
        );
        let rgb: Vec<f32> = s.iter().flat_map(|s| s.rgb).collect();
        check("points_rgb", &rgb, &g.f32("points_rgb"));
        let dfm: Vec<f32> = s.iter().flat_map(|s| s.deformation).collect();
        check("points_deformation", &dfm, &g.f32("points_deformation"));
        let sem: Vec<f32> = s.iter().flat_map(|s| s.semantics).collect();
        check("points_semantic", &sem, &g.f32("points_semantic"));
        assert!(s.iter().all(|s| s.pad == 0.0));

        let spec = grid();
        let s = gpu_samples(gpu, &field, &g.rows::<3>("grid_verts"));
        check(
            "grid_sdf_raw",
            &s.iter().map(|s| s.sdf).collect::<Vec<_>>(),
            &g.f32("grid_sdf_raw"),
        );
        let sem: Vec<f32> = s.iter().flat_map(|s| s.semantics).collect();
        check("grid_semantics", &sem, &g.f32("grid_semantics"));
        let dfm: Vec<f32> = s.iter().flat_map(|s| s.deformation).collect();
        check("grid_deformation", &dfm, &g.f32("grid_deformation"));
        let mut cubes: Vec<u32> = (0..spec.n_cubes() as u32).collect();
        let w = gpu_weights(gpu, &field, &spec, &cubes);
        check("grid_weight", &w, &g.f32("grid_weight"));
        // Ids past the grid get zeros, as on the CPU; the others do not depend on their neighbours.
        cubes.reverse();
        cubes.insert(5, u32::MAX);
        let w = gpu_weights(gpu, &field, &spec, &cubes);
        let mut cpu_w = vec![[0f32; N_CUBE_WEIGHTS]; cubes.len()];
        field.cube_weights_cpu(&spec, &cubes, &mut cpu_w);
        assert!(w[5 * 21..6 * 21].iter().all(|&v| v == 0.0));
        let cpu_flat: Vec<f32> = cpu_w.iter().flatten().copied().collect();
        check("cube weights GPU vs CPU", &w, &cpu_flat);
    });
}

/// Bounds of the per-vertex values of an extracted mesh.
#[derive(Clone, Copy)]
struct VertexBounds {
    colour: f32,
    semantic: f64,
}

const GOLDEN_PLANES: VertexBounds = VertexBounds {
    colour: COLOUR_TOL,
    semantic: VERTEX_SEMANTIC_TOL,
};
const END_TO_END: VertexBounds = VertexBounds {
    colour: E2E_COLOUR_TOL,
    semantic: E2E_VERTEX_SEMANTIC_TOL,
};

/// Compares one extracted layer with the golden mesh `prefix` (counts, faces, vertices), its empty flag, and
/// its colours and the GPU field's semantics at its vertices with the golden per-vertex values.
fn check_layer(
    gpu: &Gpu,
    g: &Golden,
    field: &dyn Field,
    name: &str,
    prefix: &str,
    out: &stdgen::extract::LayerMesh,
    bounds: VertexBounds,
) -> Comparison {
    let VertexBounds {
        colour: colour_tol,
        semantic: semantic_tol,
    } = bounds;
    let (gv, gf) = golden_mesh(g, prefix);
    let c = compare_meshes(&out.mesh.positions, &triangles(&out.mesh.indices), &gv, &gf);
    assert_matches(&format!("{name} {prefix}"), &c);
    let trig = g.i32(&format!("{prefix}_empty_fix_triggered"))[0] != 0;
    assert_eq!(out.empty, trig, "{name} {prefix}: empty flag");
    assert_eq!(out.mesh.colors.len(), out.mesh.positions.len());
    assert!(
        out.mesh.colors.iter().all(|c| c[3] == 1.0),
        "{prefix}: alpha"
    );
    let rgb: Vec<[f32; 3]> = out.mesh.colors.iter().map(|c| [c[0], c[1], c[2]]).collect();
    let bytes: Vec<[u8; 3]> = g
        .u8(&format!("{prefix}_vertex_colors_u8"))
        .chunks_exact(3)
        .map(|b| [b[0], b[1], b[2]])
        .collect();
    check_vertex_colours(
        &format!("{name} {prefix} colours"),
        &rgb,
        &c.golden_rows(&g.rows::<3>(&format!("{prefix}_vertex_rgb"))),
        &c.golden_rows(&bytes).concat(),
        colour_tol,
    );
    let s = gpu_samples(gpu, field, &out.mesh.positions);
    let sem: Vec<f32> = s.iter().flat_map(|s| s.semantics).collect();
    let want: Vec<f32> = c
        .golden_rows(&g.rows::<4>(&format!("{prefix}_vertex_semantic")))
        .concat();
    let e = rel_err(prefix, &sem, &want);
    println!("{name} {prefix}: semantics at the mesh vertices rel err {e:.3e} (bound {semantic_tol:.1e})");
    assert!(
        e <= semantic_tol,
        "{name} {prefix}: semantics rel err {e:.3e}"
    );
    c
}

fn dense_options(layers: Vec<Layer>) -> ExtractOptions {
    let mut o = ExtractOptions::new(grid());
    o.layers = layers;
    o.coarse_to_fine = false;
    o.reference_empty_fix = true;
    o
}

#[test]
fn gpu_meshes_from_images_match_golden_every_level() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        let model = Model::load(gpu, &tiny_weights(), None).unwrap();
        let planes = forward(&model, &g, None);
        let field = model.field(planes).unwrap();
        let o = dense_options(Layer::ALL.to_vec());
        let t0 = std::time::Instant::now();
        let ex = extract(gpu, &field, &o, &mut |_, _| true).unwrap();
        println!("extract: {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
        assert_eq!(ex.layers.len(), Layer::ALL.len(), "one mesh per level");
        for (l, out) in ex.layers.iter().enumerate() {
            assert_eq!(out.layer.level() as usize, l, "levels in order");
            check_layer(
                gpu,
                &g,
                &field,
                "gpu end to end",
                &format!("flexi_level{l}"),
                out,
                END_TO_END,
            );
        }
    });
}

/// The GPU decoder on the golden planes, extracted on the GPU: every level, and the forced empty-shape cases
/// from a model whose net_sdf bias is shifted by +-100 as the reference's was.
#[test]
fn gpu_field_on_golden_planes_extracts_golden_meshes_and_colours() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        let cfg = tiny_config();
        let planes = || {
            Planes::from_host(
                gpu,
                &g.f32("planes"),
                cfg.triplane_dim,
                cfg.triplane_high_res,
            )
            .unwrap()
        };
        let model = Model::load(gpu, &tiny_weights(), None).unwrap();
        let field = model.field(planes()).unwrap();
        let ex = extract(
            gpu,
            &field,
            &dense_options(Layer::ALL.to_vec()),
            &mut |_, _| true,
        )
        .unwrap();
        assert_eq!(ex.layers.len(), Layer::ALL.len(), "one mesh per level");
        for (l, out) in ex.layers.iter().enumerate() {
            assert_eq!(out.layer.level() as usize, l, "levels in order");
            let prefix = format!("flexi_level{l}");
            check_layer(
                gpu,
                &g,
                &field,
                "gpu golden planes",
                &prefix,
                out,
                GOLDEN_PLANES,
            );
        }
        for (prefix, shift) in FORCED_CASES {
            let model = Model::load(gpu, &tiny_weights_sdf_shifted(shift), None).unwrap();
            let field = model.field(planes()).unwrap();
            let ex = extract(
                gpu,
                &field,
                &dense_options(vec![Layer::Whole]),
                &mut |_, _| true,
            )
            .unwrap();
            assert_eq!(ex.layers.len(), 1);
            let prefix = format!("{prefix}_level0");
            check_layer(
                gpu,
                &g,
                &field,
                "gpu golden planes",
                &prefix,
                &ex.layers[0],
                GOLDEN_PLANES,
            );
        }
    });
}

// decoder_out: exp/tanh/division differ from the host's libm by a few ulp; bound 2e-6 absolute (outputs
// are O(1)).
const DECODER_OUT_BOUND: f32 = 2e-6;

#[test]
fn decoder_out_matches_cpu_reference_odd_sizes() {
    with_gpu(|gpu| {
        let mut rng = Rng(0x5eed);
        for n in [1usize, 13, 63, 65, 127, 1000] {
            let base = 3usize;
            let heads: Vec<f32> = (0..n * 11)
                .map(|i| {
                    // Large logits exercise the overflow-free tanh and the softmax max-subtraction.
                    if i % 17 == 0 {
                        rng.uniform(-80.0, 80.0)
                    } else {
                        rng.uniform(-4.0, 4.0)
                    }
                })
                .collect();
            let hb = gpu.buffer_from("heads", &heads).unwrap();
            let total = n + base + 2;
            let sb = gpu.buffer("samples", (total * 48) as u64).unwrap();
            let guard = vec![
                FieldSample {
                    sdf: 7.0,
                    ..Default::default()
                };
                total
            ];
            sb.write(0, &guard).unwrap();
            let mut rec = gpu.record("decoder_out test");
            decoder_out::record_samples(&mut rec, &hb, sb.all(), base as u32, n as u32, 0.02)
                .unwrap();
            rec.submit().unwrap();
            let got: Vec<FieldSample> = sb.read(0, total).unwrap();
            let mut want = guard.clone();
            cpu::decoder_out::samples(&heads, base, 0.02, &mut want);
            let flat = |s: &[FieldSample]| -> Vec<f32> { bytemuck::cast_slice(s).to_vec() };
            let (g, w) = (flat(&got), flat(&want));
            assert_eq!(g.len(), w.len(), "n {n}: length");
            let err = g
                .iter()
                .zip(&w)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            println!("decoder_out samples n {n}: max abs err {err:.2e}");
            assert!(g.iter().all(|v| v.is_finite()), "n {n}: non-finite");
            assert!(err <= DECODER_OUT_BOUND, "n {n}: {err}");

            let raw: Vec<f32> = (0..n * 21).map(|_| rng.uniform(-3.0, 3.0)).collect();
            let cubes: Vec<u32> = (0..total)
                .map(|i| if i % 7 == 3 { 999 } else { i as u32 })
                .collect();
            let rb = gpu.buffer_from("raw", &raw).unwrap();
            let cb = gpu.buffer_from("cubes", &cubes).unwrap();
            let wb = gpu.buffer_from("weights", &vec![5f32; total * 21]).unwrap();
            let mut rec = gpu.record("decoder_out weights test");
            decoder_out::record_weights(&mut rec, &rb, cb.all(), &wb, base as u32, n as u32, 500)
                .unwrap();
            rec.submit().unwrap();
            let got: Vec<f32> = wb.read(0, total * 21).unwrap();
            let mut want = vec![[5f32; 21]; total];
            cpu::decoder_out::weights(&raw, &cubes, base, 500, &mut want);
            let want: Vec<f32> = want.iter().flatten().copied().collect();
            assert_eq!(
                got, want,
                "decoder_out weights n {n} (exact: one f32 product)"
            );
        }
    });
}

#[test]
fn field_points_match_cpu_reference_odd_sizes() {
    with_gpu(|gpu| {
        let mut rng = Rng(0xc0be);
        let spec = GridSpec::stdgen([7, 7, 11]);
        let axes = gpu.buffer_from("axes", &spec.axis_table()).unwrap();
        for n in [1usize, 13, 255, 257, 1000] {
            let base = 2usize;
            let pts: Vec<[f32; 4]> = (0..n + base)
                .map(|_| {
                    [
                        rng.uniform(-2.0, 2.0),
                        rng.uniform(-2.0, 2.0),
                        rng.uniform(-2.0, 2.0),
                        9.0,
                    ]
                })
                .collect();
            let pb = gpu.buffer_from("points", &pts).unwrap();
            let out = gpu.buffer_from("xyz", &vec![7f32; n * 3 + 4]).unwrap();
            let mut rec = gpu.record("field_points pack test");
            field_points::record_pack(&mut rec, pb.all(), &out, base as u32, n as u32).unwrap();
            rec.submit().unwrap();
            let got: Vec<f32> = out.read(0, n * 3 + 4).unwrap();
            let mut want = cpu::field_points::pack(&pts, base, n);
            want.extend([7.0; 4]);
            assert_eq!(got, want, "pack n {n} (exact copy, guard words kept)");

            let cubes: Vec<u32> = (0..n + base)
                .map(|i| {
                    if i % 11 == 4 {
                        u32::MAX
                    } else {
                        (rng.next_u64() % spec.n_cubes()) as u32
                    }
                })
                .collect();
            let cb = gpu.buffer_from("cubes", &cubes).unwrap();
            let out = gpu.buffer_from("corners", &vec![7f32; n * 24 + 4]).unwrap();
            let mut rec = gpu.record("field_points corners test");
            field_points::record_cube_corners(
                &mut rec,
                spec.res,
                cb.all(),
                &axes,
                &out,
                base as u32,
                n as u32,
            )
            .unwrap();
            rec.submit().unwrap();
            let got: Vec<f32> = out.read(0, n * 24 + 4).unwrap();
            let mut want =
                cpu::field_points::cube_corners(spec.res, &spec.axis_table(), &cubes, base, n);
            // The reference reads the axis table as the kernel does; check it against the grid's own
            // vertex positions so a wrong table cannot pass both.
            for (i, &c) in cubes[base..base + n].iter().enumerate() {
                for k in 0..8 {
                    let p = if u64::from(c) < spec.n_cubes() {
                        let cc = spec.cube_coord(u64::from(c));
                        spec.vertex_position(GridSpec::cube_corner(cc, k))
                    } else {
                        [cpu::field_points::OUTSIDE; 3]
                    };
                    assert_eq!(&want[(i * 8 + k) * 3..][..3], &p, "cube {c} corner {k}");
                }
            }
            want.extend([7.0; 4]);
            assert_eq!(got, want, "cube_corners n {n} (exact: table lookups)");
        }
    });
}
