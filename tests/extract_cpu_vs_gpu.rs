//! The CPU port of the extraction graph (`extract::cpu::graph::extract_cpu`, built from the kernels' CPU
//! references) against the GPU pipeline, on the golden replay field and on an analytic field, on odd grids,
//! dense and coarse-to-fine; plus GPU determinism and coarse-to-fine == dense for a 1-Lipschitz field.
//!
//! Bounds: topology (vertex counts, indices in order), empty flags and counters must be identical: the
//! algorithm is deterministic and the sign tests see the same sdf values. Positions may differ by the GPU's
//! division/tanh/exp precision: [`POS_TOL`] absolute (model units, grids about 1-2 units wide); normals
//! (unit vectors) by [`NRM_TOL`].

mod support;

use stdgen::extract::cpu::graph::extract_cpu;
use stdgen::extract::{extract, ExtractOptions, Extraction};
use stdgen::field::{DeviceField, Field, FieldSample, GridField, N_CUBE_WEIGHTS};
use stdgen::field::{GridSpec, Layer};
use stdgen::gpu::Gpu;
use support::gpu::with_gpu;
use support::Golden;

/// Largest allowed |position difference| per coordinate between CPU and GPU.
const POS_TOL: f32 = 1e-6;
/// Largest allowed |normal difference| per coordinate between CPU and GPU.
const NRM_TOL: f32 = 1e-4;

const CASE: &str = "slrm_tiny/case.safetensors";

// ---------------------------------------------------------------------------------------------------------
// The analytic field: a little character of capsules and spheres, one semantic class per part.

fn capsule(p: [f32; 3], a: [f32; 3], b: [f32; 3], r: f32) -> f32 {
    let pa: [f32; 3] = std::array::from_fn(|i| p[i] - a[i]);
    let ba: [f32; 3] = std::array::from_fn(|i| b[i] - a[i]);
    let dot = |u: [f32; 3], v: [f32; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let h = (dot(pa, ba) / dot(ba, ba)).clamp(0.0, 1.0);
    let d: [f32; 3] = std::array::from_fn(|i| pa[i] - ba[i] * h);
    dot(d, d).sqrt() - r
}

/// Polynomial smooth minimum: its gradient is a convex combination of the arguments' gradients, so it
/// keeps the parts' 1-Lipschitz bound.
fn smin(a: f32, b: f32, k: f32) -> f32 {
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

/// Distances to the parts, indexed by class (hair, face, body, cloth).
fn parts(p: [f32; 3]) -> [f32; 4] {
    [
        capsule(p, [-0.06, 0.0, 0.62], [-0.1, 0.0, 0.5], 0.2),
        capsule(p, [0.02, 0.0, 0.55], [0.02, 0.0, 0.6], 0.19),
        capsule(p, [0.0, 0.0, -0.7], [0.0, 0.0, 0.35], 0.17),
        capsule(p, [0.0, 0.0, -0.35], [0.0, 0.0, 0.2], 0.23),
    ]
}

/// Colour: smooth in position with every component 1.5-Lipschitz (see [`color_tol`]).
fn rgb(p: [f32; 3]) -> [f32; 3] {
    [
        0.5 + 0.5 * (3.0 * p[0]).sin(),
        0.5 + 0.5 * (2.0 * p[1]).cos(),
        0.5 + 0.4 * p[2],
    ]
}
const RGB_LIPSCHITZ: f32 = 1.5;

fn blob_sample(p: [f32; 3], voxel: f32) -> FieldSample {
    let d = parts(p);
    let sdf = smin(smin(d[0], d[1], 0.05), smin(d[2], d[3], 0.05), 0.05);
    let e = d.map(|x| (-x / 0.04).exp());
    let sum: f32 = e.iter().sum();
    FieldSample {
        sdf,
        semantics: e.map(|x| x / sum),
        rgb: rgb(p),
        deformation: [
            0.05 * voxel * (5.0 * p[1]).sin(),
            0.05 * voxel * (5.0 * p[2]).sin(),
            0.05 * voxel * (5.0 * p[0]).sin(),
        ],
        pad: 0.0,
    }
}

/// Raw cube weights that exercise the alpha/beta/gamma normalisation.
fn blob_weights(c: u32) -> [f32; N_CUBE_WEIGHTS] {
    std::array::from_fn(|j| 0.4 * (c as f32 * 0.37 + j as f32 * 1.3).sin())
}

/// The analytic field on the CPU; on the GPU its samples on `grid`'s lattice (every point the extraction
/// asks the field about before the colours is a lattice point of `grid`, coarse points included).
struct Blobs {
    grid: GridSpec,
    voxel: f32,
    replay: GridField,
}

impl Blobs {
    fn new(grid: GridSpec) -> Blobs {
        let voxel = (0..3)
            .map(|a| grid.scale[a] / grid.res[a] as f32)
            .fold(0.0, f32::max);
        let samples = (0..grid.n_vertices())
            .map(|v| blob_sample(grid.vertex_position(grid.vertex_coord(v)), voxel))
            .collect();
        let weights = (0..grid.n_cubes() as u32).map(blob_weights).collect();
        let replay = GridField::new(grid, samples, weights).unwrap();
        Blobs {
            grid,
            voxel,
            replay,
        }
    }
}

impl Field for Blobs {
    fn name(&self) -> &str {
        "blobs"
    }
    fn eval_points_cpu(&self, points: &[[f32; 3]], out: &mut [FieldSample]) {
        for (p, o) in points.iter().zip(out.iter_mut()) {
            *o = blob_sample(*p, self.voxel);
        }
    }
    fn cube_weights_cpu(&self, _grid: &GridSpec, cubes: &[u32], out: &mut [[f32; N_CUBE_WEIGHTS]]) {
        for (&c, o) in cubes.iter().zip(out.iter_mut()) {
            *o = blob_weights(c);
        }
    }
    fn device<'f>(&'f self, gpu: &Gpu) -> stdgen::Result<Box<dyn DeviceField + 'f>> {
        self.replay.device(gpu)
    }
}

/// Colours: the GPU answers a dual vertex with the sample of its nearest lattice vertex, the CPU with the
/// analytic colour at the vertex, so they differ by at most the colour's Lipschitz constant times the
/// distance to the nearest lattice vertex (half a voxel diagonal, deformation included).
fn color_tol(grid: &GridSpec) -> f32 {
    let h: f32 = (0..3)
        .map(|a| (grid.scale[a] / grid.res[a] as f32).powi(2))
        .sum::<f32>()
        .sqrt();
    RGB_LIPSCHITZ * (0.5 * h + 0.1 * h)
}

// ---------------------------------------------------------------------------------------------------------
// The golden replay field (as tests/golden_grid_gpu.rs builds it).

fn golden_grid() -> GridSpec {
    GridSpec::stdgen([8, 8, 12])
}

fn golden_field(g: &Golden, shift: f32) -> GridField {
    let sdf = g.f32("grid_sdf_raw");
    let sem = g.rows::<4>("grid_semantics");
    let def = g.rows::<3>("grid_deformation");
    let samples: Vec<FieldSample> = (0..sdf.len())
        .map(|i| FieldSample {
            sdf: sdf[i] + shift,
            semantics: sem[i],
            rgb: [0.5; 3],
            deformation: def[i],
            pad: 0.0,
        })
        .collect();
    GridField::new(golden_grid(), samples, g.rows::<21>("grid_weight")).unwrap()
}

// ---------------------------------------------------------------------------------------------------------

fn options(grid: GridSpec, coarse_to_fine: bool) -> ExtractOptions {
    let mut o = ExtractOptions::new(grid);
    o.layers = Layer::ALL.to_vec();
    o.coarse_to_fine = coarse_to_fine;
    o.reference_empty_fix = !coarse_to_fine;
    o
}

fn max_diff<const N: usize>(a: &[[f32; N]], b: &[[f32; N]]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..N).map(move |i| (x[i] - y[i]).abs()))
        .fold(0.0, f32::max)
}

fn all_finite<const N: usize>(a: &[[f32; N]]) -> bool {
    a.iter().all(|x| x.iter().all(|v| v.is_finite()))
}

/// Asserts the CPU extraction matches the GPU one within the bounds and that some layer has a surface;
/// returns the largest position, normal and colour differences.
fn assert_same(name: &str, cpu: &Extraction, gpu: &Extraction, col_tol: f32) -> [f32; 3] {
    let w = assert_same_meshes(name, cpu, gpu, col_tol);
    let any_faces = cpu.layers.iter().any(|l| !l.mesh.indices.is_empty());
    assert!(
        any_faces,
        "{name}: no layer has a surface, the comparison says nothing"
    );
    w
}

/// [`assert_same`] without requiring a surface (for cases where "no surface" is the expected answer).
fn assert_same_meshes(name: &str, cpu: &Extraction, gpu: &Extraction, col_tol: f32) -> [f32; 3] {
    let (sc, sg) = (&cpu.stats, &gpu.stats);
    assert_eq!(sc.total_bricks, sg.total_bricks, "{name}: total bricks");
    assert_eq!(sc.active_bricks, sg.active_bricks, "{name}: active bricks");
    assert_eq!(sc.field_evals, sg.field_evals, "{name}: field evaluations");
    assert_eq!(
        sc.cube_weight_evals, sg.cube_weight_evals,
        "{name}: cube-weight evaluations"
    );
    assert_eq!(cpu.layers.len(), gpu.layers.len(), "{name}: layers");
    assert!(!cpu.layers.is_empty(), "{name}: no layer");
    let mut worst = [0.0f32; 3];
    for (c, g) in cpu.layers.iter().zip(&gpu.layers) {
        let l = format!("{name} {}", c.layer.name());
        assert_eq!(c.layer, g.layer, "{l}");
        assert_eq!(c.empty, g.empty, "{l}: empty flag");
        let (mc, mg) = (&c.mesh, &g.mesh);
        assert_eq!(mc.positions.len(), mg.positions.len(), "{l}: vertex count");
        assert_eq!(mc.normals.len(), mg.normals.len(), "{l}: normal count");
        assert_eq!(mc.colors.len(), mg.colors.len(), "{l}: colour count");
        assert!(mc.indices == mg.indices, "{l}: indices differ");
        for m in [mc, mg] {
            assert!(
                all_finite(&m.positions) && all_finite(&m.normals) && all_finite(&m.colors),
                "{l}: NaN/inf"
            );
        }
        let d = [
            max_diff(&mc.positions, &mg.positions),
            max_diff(&mc.normals, &mg.normals),
            max_diff(&mc.colors, &mg.colors),
        ];
        println!(
            "{l}: {} vertices, {} triangles, max |dpos| {:e}, |dnormal| {:e}, |dcolour| {:e}",
            mc.positions.len(),
            mc.indices.len() / 3,
            d[0],
            d[1],
            d[2]
        );
        assert!(
            d[0] <= POS_TOL,
            "{l}: position difference {:e} > {POS_TOL:e}",
            d[0]
        );
        assert!(
            d[1] <= NRM_TOL,
            "{l}: normal difference {:e} > {NRM_TOL:e}",
            d[1]
        );
        assert!(
            d[2] <= col_tol,
            "{l}: colour difference {:e} > {col_tol:e}",
            d[2]
        );
        for a in 0..3 {
            worst[a] = worst[a].max(d[a]);
        }
    }
    worst
}

/// The GPU extraction, which must return the requested layers in order.
fn run_gpu(gpu: &Gpu, field: &dyn Field, opts: &ExtractOptions) -> Extraction {
    let ex = extract(gpu, field, opts, &mut |_, _| true).unwrap();
    assert_layers(&ex, opts, "gpu");
    ex
}

/// The CPU port of the extraction, which must return the requested layers in order.
fn run_cpu(field: &dyn Field, opts: &ExtractOptions) -> Extraction {
    let ex = extract_cpu(field, opts).unwrap();
    assert_layers(&ex, opts, "cpu");
    ex
}

fn assert_layers(ex: &Extraction, opts: &ExtractOptions, what: &str) {
    let got: Vec<Layer> = ex.layers.iter().map(|l| l.layer).collect();
    assert_eq!(got, opts.layers, "{what}: the requested layers, in order");
}

#[test]
fn cpu_port_matches_gpu_on_golden_replay() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        let field = golden_field(&g, 0.0);
        for c2f in [false, true] {
            let opts = options(golden_grid(), c2f);
            let cpu = run_cpu(&field, &opts);
            let gpu_ex = run_gpu(gpu, &field, &opts);
            let w = assert_same(&format!("golden c2f={c2f}"), &cpu, &gpu_ex, 0.0);
            println!("golden c2f={c2f}: worst {w:?}");
        }
    });
}

#[test]
fn cpu_port_matches_gpu_on_golden_forced_empty_fix() {
    with_gpu(|gpu| {
        let g = Golden::open(CASE);
        for shift in [100.0f32, -100.0] {
            let field = golden_field(&g, shift);
            let mut opts = options(golden_grid(), false);
            opts.layers = vec![Layer::Whole];
            let cpu = run_cpu(&field, &opts);
            assert!(cpu.layers[0].empty, "shift {shift}: the fix must trigger");
            let gpu_ex = run_gpu(gpu, &field, &opts);
            assert_same(&format!("golden shift {shift}"), &cpu, &gpu_ex, 0.0);
        }
    });
}

#[test]
fn cpu_port_matches_gpu_on_analytic_field_odd_grids() {
    with_gpu(|gpu| {
        for res in [[13, 11, 17], [16, 8, 7], [31, 29, 45]] {
            let grid = GridSpec::stdgen(res);
            let field = Blobs::new(grid);
            for c2f in [false, true] {
                let opts = options(grid, c2f);
                let cpu = run_cpu(&field, &opts);
                let gpu_ex = run_gpu(gpu, &field, &opts);
                let name = format!("blobs {res:?} c2f={c2f}");
                let w = assert_same(&name, &cpu, &gpu_ex, color_tol(&field.grid));
                println!("{name}: worst {w:?}");
            }
        }
    });
}

fn bits<const N: usize>(a: &[[f32; N]]) -> Vec<[u32; N]> {
    a.iter().map(|x| x.map(f32::to_bits)).collect()
}

#[test]
fn gpu_extraction_is_bit_reproducible() {
    with_gpu(|gpu| {
        let grid = GridSpec::stdgen([31, 29, 45]);
        let field = Blobs::new(grid);
        let opts = options(grid, true);
        let a = run_gpu(gpu, &field, &opts);
        let b = run_gpu(gpu, &field, &opts);
        let mut n_vertices = 0;
        for (x, y) in a.layers.iter().zip(&b.layers) {
            n_vertices += x.mesh.positions.len();
            assert_eq!(
                bits(&x.mesh.positions),
                bits(&y.mesh.positions),
                "{:?}",
                x.layer
            );
            assert_eq!(
                bits(&x.mesh.normals),
                bits(&y.mesh.normals),
                "{:?}",
                x.layer
            );
            assert_eq!(bits(&x.mesh.colors), bits(&y.mesh.colors), "{:?}", x.layer);
            assert_eq!(x.mesh.indices, y.mesh.indices, "{:?}", x.layer);
        }
        assert!(n_vertices > 0);
    });
}

/// Coarse-to-fine gives exactly the dense mesh when the sdf is 1-Lipschitz and the margin is 1 coarse
/// voxel: a fine vertex v with f(v) < 0 is within one fine step per axis of its nearest coarse vertex c, so
/// f(c) < |v - c| <= sqrt(3) h_max < 2 h_max = the margin, and c is flagged. Every vertex the mesh depends
/// on (corners of sign-changing cubes and of their C16/C19 neighbours, and the 6-neighbours the cloth/hair
/// restore looks at) is within two fine steps of such a v, so its nearest coarse vertex is within one coarse
/// step of c: the 3x3x3 dilation activates its brick. Every layer sdf is >= f (the restore puts f back), so
/// layer insides are inside f. Vertex order agrees because sparse slots are dense slots with inactive
/// bricks left out, in the same brick order.
#[test]
fn coarse_to_fine_equals_dense_for_lipschitz_field() {
    for res in [[31, 29, 45], [63, 61, 95]] {
        let grid = GridSpec::stdgen(res);
        let field = Blobs::new(grid);
        let dense = run_cpu(&field, &options(grid, false));
        let mut sparse_opts = options(grid, true);
        sparse_opts.reference_empty_fix = true;
        let sparse = run_cpu(&field, &sparse_opts);
        println!(
            "{res:?}: {} of {} bricks active",
            sparse.stats.active_bricks, sparse.stats.total_bricks
        );
        assert!(
            sparse.stats.active_bricks < sparse.stats.total_bricks,
            "{res:?}: the proposal dropped no brick, so the test checks nothing"
        );
        for (d, s) in dense.layers.iter().zip(&sparse.layers) {
            assert_eq!(d.empty, s.empty, "{res:?} {:?}", d.layer);
            assert!(
                !d.mesh.indices.is_empty(),
                "{res:?} {:?}: empty mesh",
                d.layer
            );
            assert_eq!(d.mesh.indices, s.mesh.indices, "{res:?} {:?}", d.layer);
            assert_eq!(
                bits(&d.mesh.positions),
                bits(&s.mesh.positions),
                "{res:?} {:?}",
                d.layer
            );
            assert_eq!(
                bits(&d.mesh.normals),
                bits(&s.mesh.normals),
                "{res:?} {:?}",
                d.layer
            );
        }
    }
}

/// The same on the GPU, where the field is the lattice replay.
#[test]
fn gpu_coarse_to_fine_equals_dense_for_lipschitz_field() {
    with_gpu(|gpu| {
        let grid = GridSpec::stdgen([31, 29, 45]);
        let field = Blobs::new(grid);
        let dense = run_gpu(gpu, &field, &options(grid, false));
        let sparse = run_gpu(gpu, &field, &options(grid, true));
        assert!(sparse.stats.active_bricks < sparse.stats.total_bricks);
        for (d, s) in dense.layers.iter().zip(&sparse.layers) {
            assert!(!d.mesh.indices.is_empty(), "{:?}: empty mesh", d.layer);
            assert_eq!(d.mesh.indices, s.mesh.indices, "{:?}", d.layer);
            assert_eq!(
                bits(&d.mesh.positions),
                bits(&s.mesh.positions),
                "{:?}",
                d.layer
            );
            assert_eq!(
                bits(&d.mesh.normals),
                bits(&s.mesh.normals),
                "{:?}",
                d.layer
            );
        }
    });
}

/// The empty-shape fix's edge cases on the GPU, checked against the dense CPU reference through the CPU
/// port (whose `empty_fix` is unit-tested against `extract::cpu::dense_layer_sdf::apply_empty_fix`): a truncated
/// sdf whose maximum is exactly -1 (the shell update is 0, so the reference leaves the shell alone), and a
/// 4-cube axis (the centre lies in the shell and the shell's value wins).
#[test]
fn gpu_empty_fix_follows_the_reference_edge_cases() {
    with_gpu(|gpu| {
        for (res, value) in [([7, 6, 9], -1.0f32), ([4, 6, 9], -0.5), ([4, 6, 9], -1.0)] {
            let grid = GridSpec::stdgen(res);
            let samples = (0..grid.n_vertices())
                .map(|v| FieldSample {
                    sdf: value - (v % 3) as f32 * 0.25,
                    semantics: [0.25; 4],
                    rgb: [0.5; 3],
                    ..Default::default()
                })
                .collect();
            let field = GridField::new(grid, samples, Vec::new()).unwrap();
            let mut opts = options(grid, false);
            opts.layers = vec![Layer::Whole];
            let cpu = run_cpu(&field, &opts);
            assert!(cpu.layers[0].empty);
            let gpu_ex = run_gpu(gpu, &field, &opts);
            // With a 4-cube axis the shell covers the centre: every vertex is inside, so no surface,
            // unless the shell update is 0 (maximum -1) and the centre keeps its own update.
            let n_faces = cpu.layers[0].mesh.indices.len();
            let none = res[0] == 4 && value != -1.0;
            assert_eq!(n_faces == 0, none, "{res:?} {value}: {n_faces} indices");
            assert_same_meshes(&format!("empty fix {res:?} {value}"), &cpu, &gpu_ex, 0.0);
        }
    });
}
