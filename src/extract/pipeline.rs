//! The extraction on the GPU: coarse-to-fine proposal on a sparse brick lattice, per-layer SDFs and
//! FlexiCubes, all as recorded submissions of the kernels in `shaders/`.
//!
//! Storage is sparse at fine resolution: the fine lattice is cut into 8x8x8-vertex bricks; only bricks the
//! proposal marks are stored and evaluated (every vertex of an active brick is evaluated, so the active set
//! is the nearest-upsampled, 3x3x3-dilated coarse mask rounded up to whole bricks). Dense mode marks every
//! brick and runs the same code, which is how the two are compared.

use crate::field::GridSpec;
use crate::field::Layer;
use crate::field::{DeviceField, Field, FieldSample, N_CUBE_WEIGHTS};
use crate::gpu::{Budget, Buffer, Gpu, Timings};
use crate::kernels::lattice::{brick_dims, coarse_dims, LatticeParams, BRICK_VERTS};
use crate::kernels::scan::Scan;
use crate::mesh::Mesh;
use crate::{kernel_def, Error, Result};
use std::sync::Arc;
use std::time::Instant;

/// Points evaluated per field submission (bounded so point and sample buffers stay small).
const BATCH_POINTS: u64 = 1 << 20;

/// How to extract.
#[derive(Debug, Clone)]
pub struct ExtractOptions {
    /// The fine grid.
    pub grid: GridSpec,
    /// Layers to extract, in output order.
    pub layers: Vec<Layer>,
    /// Coarse-to-fine proposal (true) or every brick (dense).
    pub coarse_to_fine: bool,
    /// Device-memory budget in bytes for the whole extraction.
    pub memory_budget: u64,
    /// Proposal threshold in coarse voxels: a coarse sample with sdf below `margin * voxel` counts as inside.
    /// 1 voxel makes the proposal conservative for distance-like fields (see `DESIGN.md`); 0 is the paper's rule.
    pub margin_voxels: f32,
    /// Apply the reference's empty-shape fix on dense lattices (golden replays); otherwise an empty layer is
    /// returned as an empty mesh.
    pub reference_empty_fix: bool,
}

impl ExtractOptions {
    /// Default options on `grid`: the shipped layers, coarse-to-fine, 4 GiB budget.
    pub fn new(grid: GridSpec) -> ExtractOptions {
        ExtractOptions {
            grid,
            layers: Layer::DEFAULT.to_vec(),
            coarse_to_fine: true,
            memory_budget: 4 << 30,
            margin_voxels: 1.0,
            reference_empty_fix: false,
        }
    }
}

/// What extraction stage is running (reported to progress callbacks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Stage {
    /// Coarse field evaluation and proposal.
    Proposal = 1,
    /// Fine field evaluation on the active set.
    Field = 2,
    /// Layer SDF and FlexiCubes.
    Extract = 3,
    /// Vertex colours.
    Colors = 4,
    /// The reconstruction network (encoder + transformer), before extraction.
    Network = 5,
}

/// Per-stage wall and GPU time.
#[derive(Debug, Clone, Default)]
pub struct StageTime {
    /// Stage name.
    pub name: &'static str,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// GPU seconds (sum of dispatch timestamps).
    pub gpu_s: f64,
}

/// Counters of one extraction.
#[derive(Debug, Clone, Default)]
pub struct ExtractStats {
    /// Field evaluations at points (coarse + fine + colour).
    pub field_evals: u64,
    /// Cube-weight evaluations.
    pub cube_weight_evals: u64,
    /// Active bricks and total bricks of the fine lattice.
    pub active_bricks: u64,
    /// Bricks of the fine lattice.
    pub total_bricks: u64,
    /// Per-stage times.
    pub stages: Vec<StageTime>,
    /// GPU time per kernel.
    pub kernels: Timings,
    /// Peak device memory of this extraction (bytes).
    pub peak_device_bytes: u64,
}

impl ExtractStats {
    fn stage(&mut self, name: &'static str, t0: Instant, gpu: &Timings) {
        self.kernels.merge(gpu);
        let wall_s = t0.elapsed().as_secs_f64();
        let gpu_s = gpu.total_ns as f64 * 1e-9;
        match self.stages.iter_mut().find(|s| s.name == name) {
            Some(s) => {
                s.wall_s += wall_s;
                s.gpu_s += gpu_s;
            }
            None => self.stages.push(StageTime {
                name,
                wall_s,
                gpu_s,
            }),
        }
    }
}

/// One extracted layer, in the MODEL frame (z up), exactly as FlexiCubes produces it.
#[derive(Debug, Clone)]
pub struct LayerMesh {
    /// Which layer.
    pub layer: Layer,
    /// Positions, normals, colours and triangles in the model frame.
    pub mesh: Mesh,
    /// Whether the layer SDF had no inside (or no outside): the reference's empty-shape case.
    pub empty: bool,
}

/// The result of an extraction.
#[derive(Debug, Clone)]
pub struct Extraction {
    /// The layers, in the requested order.
    pub layers: Vec<LayerMesh>,
    /// Counters and timings.
    pub stats: ExtractStats,
}

/// Progress callback: `(stage, fraction) -> keep going`.
pub type Progress<'p> = &'p mut dyn FnMut(Stage, f32) -> bool;

/// Validates options before any GPU work.
pub fn validate(opts: &ExtractOptions) -> Result<()> {
    opts.grid.validate()?;
    if opts.grid.n_vertices() >= u32::MAX as u64 / 2 {
        return Err(Error::invalid(format!(
            "grid {}x{}x{} has {} vertices; at most {} are supported",
            opts.grid.res[0],
            opts.grid.res[1],
            opts.grid.res[2],
            opts.grid.n_vertices(),
            u32::MAX / 2
        )));
    }
    if opts.layers.is_empty() {
        return Err(Error::invalid("no layers requested"));
    }
    if !(opts.margin_voxels.is_finite() && opts.margin_voxels >= 0.0) {
        return Err(Error::invalid(format!(
            "proposal margin {} must be >= 0",
            opts.margin_voxels
        )));
    }
    if opts.memory_budget == 0 {
        return Err(Error::invalid("memory budget 0"));
    }
    Ok(())
}

/// Device bytes per stored vertex slot: sdf, semantics, deformation, level sdf, cube flags, scan, cube map.
const BYTES_PER_SLOT: u64 = 4 + 16 + 16 + 4 + 4 + 4 + 4 + 4;

/// Estimated device bytes of a dense extraction of `grid` (what dense mode would allocate up front).
pub fn dense_bytes(grid: &GridSpec) -> u64 {
    let nb = brick_dims(grid.res);
    nb.iter().map(|&n| n as u64).product::<u64>() * BRICK_VERTS * BYTES_PER_SLOT
}

struct Lattice {
    n_bricks: u64,
    params: LatticeParams,
    axes: Buffer,
    bricks: Buffer,
    brick_slot: Buffer,
}

impl Lattice {
    fn slots(&self) -> u64 {
        self.n_bricks * BRICK_VERTS
    }
}

fn read_u32(buf: &Buffer, index: u64) -> Result<u32> {
    Ok(buf.read::<u32>(index * 4, 1)?[0])
}

fn cancelled(progress: &mut Progress<'_>, stage: Stage, f: f32) -> Result<()> {
    if progress(stage, f) {
        Ok(())
    } else {
        Err(Error::Cancelled)
    }
}

/// Extracts the requested layers of `field` on the GPU.
pub fn extract(
    gpu: &Gpu,
    field: &dyn Field,
    opts: &ExtractOptions,
    mut progress: Progress<'_>,
) -> Result<Extraction> {
    validate(opts)?;
    let grid = &opts.grid;
    let budget = Budget::new(opts.memory_budget);
    let max_binding = gpu.max_binding_bytes();
    let mut stats = ExtractStats::default();
    let nb = brick_dims(grid.res);
    stats.total_bricks = nb.iter().map(|&n| n as u64).product();
    super::rules::check_dense_budget(opts)?;
    if !opts.coarse_to_fine {
        let per_binding = stats.total_bricks * BRICK_VERTS * 16;
        if per_binding > max_binding {
            return Err(Error::OverBudget(format!(
                "dense extraction of grid {}x{}x{} needs {per_binding} bytes in one binding (vertex semantics); the device binds at most {max_binding} bytes (use coarse-to-fine)",
                grid.res[0], grid.res[1], grid.res[2]
            )));
        }
    }
    let dev_field = field.device(gpu)?;
    let dev_field: &dyn DeviceField = dev_field.as_ref();
    let mut params = LatticeParams::new(grid.res, nb);
    params.dense = u32::from(!opts.coarse_to_fine);
    let axes = gpu.buffer_from_in(&budget, "grid axes", &grid.axis_table())?;
    let brick_flags = gpu.buffer_in(&budget, "brick flags", stats.total_bricks * 4)?;
    let brick_scan = gpu.buffer_in(&budget, "brick scan", (stats.total_bricks + 1) * 4)?;
    let brick_slot = gpu.buffer_in(&budget, "brick slot", stats.total_bricks * 4)?;
    let points = gpu.buffer_in(&budget, "field points", BATCH_POINTS * 16)?;
    let samples = gpu.buffer_in(
        &budget,
        "field samples",
        BATCH_POINTS * std::mem::size_of::<FieldSample>() as u64,
    )?;

    // Proposal: coarse field, inside flags, dilation + upsampling to bricks.
    let t0 = Instant::now();
    let mut timings = Timings::default();
    if opts.coarse_to_fine {
        let cd = coarse_dims(grid.res);
        let n_coarse = cd.iter().map(|&n| n as u64).product::<u64>();
        params.cres_x = cd[0];
        params.cres_y = cd[1];
        params.cres_z = cd[2];
        params.margin = super::rules::proposal_margin(opts);
        let coarse_flags = gpu.buffer_in(&budget, "coarse flags", n_coarse * 4)?;
        let mut done = 0u64;
        while done < n_coarse {
            let n = (n_coarse - done).min(BATCH_POINTS);
            let p = params.items(done, n);
            let mut rec = gpu.record("coarse field");
            rec.dispatch(
                &kernel_def!(proposal::coarse_points),
                &[axes.all(), points.all()],
                &p,
                n,
            )?;
            dev_field.record_points(&mut rec, points.all(), samples.all(), n as u32)?;
            rec.dispatch(
                &kernel_def!(proposal::coarse_inside),
                &[samples.all(), coarse_flags.all()],
                &p,
                n,
            )?;
            timings.merge(&rec.submit()?);
            done += n;
            stats.field_evals += n;
            cancelled(
                &mut progress,
                Stage::Proposal,
                done as f32 / n_coarse as f32,
            )?;
        }
        let mut rec = gpu.record("mark bricks");
        rec.dispatch(
            &kernel_def!(proposal::mark_bricks),
            &[coarse_flags.all(), brick_flags.all()],
            &params.items(0, stats.total_bricks),
            stats.total_bricks,
        )?;
        timings.merge(&rec.submit()?);
    } else {
        let mut rec = gpu.record("dense bricks");
        rec.fill(&brick_flags, 1);
        rec.submit()?;
    }
    let scan_bricks = Scan::new(gpu, &budget, stats.total_bricks)?;
    let mut rec = gpu.record("compact bricks");
    scan_bricks.record(&mut rec, &brick_flags, &brick_scan, stats.total_bricks)?;
    timings.merge(&rec.submit()?);
    let n_active = read_u32(&brick_scan, stats.total_bricks)? as u64;
    stats.active_bricks = n_active;
    let bricks = gpu.buffer_in(&budget, "active bricks", n_active.max(1) * 4)?;
    let mut rec = gpu.record("compact bricks");
    rec.dispatch(
        &kernel_def!(proposal::compact_bricks),
        &[
            brick_flags.all(),
            brick_scan.all(),
            bricks.all(),
            brick_slot.all(),
        ],
        &params.items(0, stats.total_bricks),
        stats.total_bricks,
    )?;
    timings.merge(&rec.submit()?);
    drop((brick_flags, brick_scan, scan_bricks));
    stats.stage("proposal", t0, &timings);

    let lat = Lattice {
        n_bricks: n_active,
        params,
        axes,
        bricks,
        brick_slot,
    };
    let slots = lat.slots();
    if slots * 16 > max_binding {
        return Err(Error::OverBudget(format!(
            "{n_active} active bricks need {} bytes in one binding (vertex semantics); the device binds at most {max_binding} bytes",
            slots * 16
        )));
    }
    let need = slots * BYTES_PER_SLOT;
    if budget.used() + need > budget.limit() {
        return Err(Error::OverBudget(format!(
            "{n_active} active bricks need about {need} bytes of device memory, over the budget of {} bytes",
            budget.limit()
        )));
    }

    // Fine field on the active bricks.
    let t0 = Instant::now();
    let mut timings = Timings::default();
    let vsdf = gpu.buffer_in(&budget, "vertex sdf", slots.max(1) * 4)?;
    let vsem = gpu.buffer_in(&budget, "vertex semantics", slots.max(1) * 16)?;
    let vdef = gpu.buffer_in(&budget, "vertex deformation", slots.max(1) * 16)?;
    let mut done = 0u64;
    while done < slots {
        let n = (slots - done).min(BATCH_POINTS);
        let p = lat.params.items(done, n);
        let mut rec = gpu.record("fine field");
        rec.dispatch(
            &kernel_def!(brick_samples::brick_points),
            &[lat.axes.all(), lat.bricks.all(), points.all()],
            &p,
            n,
        )?;
        dev_field.record_points(&mut rec, points.all(), samples.all(), n as u32)?;
        rec.dispatch(
            &kernel_def!(brick_samples::scatter_samples),
            &[
                lat.bricks.all(),
                samples.all(),
                vsdf.all(),
                vsem.all(),
                vdef.all(),
            ],
            &p,
            n,
        )?;
        timings.merge(&rec.submit()?);
        done += n;
        stats.field_evals += n;
        cancelled(
            &mut progress,
            Stage::Field,
            done as f32 / slots.max(1) as f32,
        )?;
    }
    stats.stage("field", t0, &timings);

    let dmc = gpu.buffer_from_in(
        &budget,
        "dmc table",
        &super::dmc_table::DmcTable::reference().packed(),
    )?;
    let scan = Scan::new(gpu, &budget, slots.max(1))?;
    let lsdf = gpu.buffer_in(&budget, "level sdf", slots.max(1) * 4)?;
    let surf_flags = gpu.buffer_in(&budget, "surface flags", slots.max(1) * 4)?;
    let surf_scan = gpu.buffer_in(&budget, "surface scan", (slots + 1) * 4)?;
    let cube_surf = gpu.buffer_in(&budget, "cube to surface", slots.max(1) * 4)?;
    let counters = gpu.buffer_in(&budget, "layer counters", 16)?;
    let res = Resident {
        gpu,
        budget: &budget,
        lat: &lat,
        vsdf: &vsdf,
        vsem: &vsem,
        vdef: &vdef,
        dmc: &dmc,
        scan: &scan,
        lsdf: &lsdf,
        surf_flags: &surf_flags,
        surf_scan: &surf_scan,
        cube_surf: &cube_surf,
        counters: &counters,
        points: &points,
        samples: &samples,
        field: dev_field,
    };
    let mut layers = Vec::new();
    for (i, &layer) in opts.layers.iter().enumerate() {
        let out = res.layer(layer, opts, &mut stats)?;
        layers.push(out);
        cancelled(
            &mut progress,
            Stage::Extract,
            (i + 1) as f32 / opts.layers.len() as f32,
        )?;
    }
    stats.peak_device_bytes = budget.peak();
    Ok(Extraction { layers, stats })
}

/// Buffers that live across the per-layer passes.
struct Resident<'r> {
    gpu: &'r Gpu,
    budget: &'r Arc<Budget>,
    lat: &'r Lattice,
    vsdf: &'r Buffer,
    vsem: &'r Buffer,
    vdef: &'r Buffer,
    dmc: &'r Buffer,
    scan: &'r Scan,
    lsdf: &'r Buffer,
    surf_flags: &'r Buffer,
    surf_scan: &'r Buffer,
    cube_surf: &'r Buffer,
    counters: &'r Buffer,
    points: &'r Buffer,
    samples: &'r Buffer,
    field: &'r dyn DeviceField,
}

impl Resident<'_> {
    fn layer(
        &self,
        layer: Layer,
        opts: &ExtractOptions,
        stats: &mut ExtractStats,
    ) -> Result<LayerMesh> {
        let gpu = self.gpu;
        let lat = self.lat;
        let slots = lat.slots();
        let dense = !opts.coarse_to_fine;
        let t0 = Instant::now();
        let mut timings = Timings::default();
        let mut p = lat.params.items(0, slots);
        p.level = layer.level();
        self.counters.write(0, &[0u32, 0, u32::MAX, 0])?;
        let mut rec = gpu.record("layer sdf");
        rec.dispatch(
            &kernel_def!(layer_sdf::layer_sdf),
            &[
                lat.bricks.all(),
                lat.brick_slot.all(),
                self.vsdf.all(),
                self.vsem.all(),
                self.lsdf.all(),
                self.counters.all(),
            ],
            &p,
            slots,
        )?;
        timings.merge(&rec.submit()?);
        let c: Vec<u32> = self.counters.read(0, 4)?;
        let (pos, neg) = (c[0], c[1]);
        let empty =
            super::rules::layer_is_empty(&opts.grid, pos, neg, lat.n_bricks, stats.total_bricks);
        let empty_mesh = |stats: &mut ExtractStats, timings: &Timings| {
            stats.stage("extract", t0, timings);
            Ok(LayerMesh {
                layer,
                mesh: Mesh::default(),
                empty: true,
            })
        };
        if empty {
            if !(dense && opts.reference_empty_fix) {
                return empty_mesh(stats, &timings);
            }
            let mut fp = p;
            (fp.aux0, fp.aux1) = super::rules::empty_fix_words(c[2], c[3]);
            let mut rec = gpu.record("empty fix");
            rec.dispatch(
                &kernel_def!(layer_sdf::empty_fix),
                &[lat.bricks.all(), self.lsdf.all()],
                &fp,
                slots,
            )?;
            timings.merge(&rec.submit()?);
        }

        // Surface cubes.
        let mut rec = gpu.record("surface cubes");
        rec.dispatch(
            &kernel_def!(flexicubes::surface_cubes),
            &[
                lat.bricks.all(),
                lat.brick_slot.all(),
                self.lsdf.all(),
                self.surf_flags.all(),
            ],
            &p,
            slots,
        )?;
        self.scan
            .record(&mut rec, self.surf_flags, self.surf_scan, slots)?;
        timings.merge(&rec.submit()?);
        let n_surf = read_u32(self.surf_scan, slots)? as u64;
        if n_surf == 0 {
            let mut out = empty_mesh(stats, &timings)?;
            out.empty = empty;
            return Ok(out);
        }
        let b = self.budget;
        let surf_cubes = gpu.buffer_in(b, "surface cubes", n_surf * 4)?;
        let surf_ids = gpu.buffer_in(b, "surface cube ids", n_surf * 4)?;
        let weights = gpu.buffer_in(b, "cube weights", n_surf * N_CUBE_WEIGHTS as u64 * 4)?;
        let surf_case = gpu.buffer_in(b, "surface case", n_surf * 4)?;
        let counts = gpu.buffer_in(b, "counts", n_surf * 4)?;
        let vd_scan = gpu.buffer_in(b, "dual vertex scan", (n_surf + 1) * 4)?;
        let quad_scan = gpu.buffer_in(b, "quad scan", (n_surf + 1) * 4)?;
        let ps = lat.params.items(0, n_surf);
        let mut rec = gpu.record("dual vertex count");
        rec.dispatch(
            &kernel_def!(flexicubes::compact_cubes),
            &[
                lat.bricks.all(),
                self.surf_flags.all(),
                self.surf_scan.all(),
                surf_cubes.all(),
                self.cube_surf.all(),
                surf_ids.all(),
            ],
            &p,
            slots,
        )?;
        self.field.record_cube_weights(
            &mut rec,
            &opts.grid,
            surf_ids.all(),
            &weights,
            n_surf as u32,
        )?;
        rec.dispatch(
            &kernel_def!(flexicubes::count_vd),
            &[
                lat.bricks.all(),
                lat.brick_slot.all(),
                self.lsdf.all(),
                self.dmc.all(),
                surf_cubes.all(),
                surf_case.all(),
                counts.all(),
            ],
            &ps,
            n_surf,
        )?;
        self.scan.record(&mut rec, &counts, &vd_scan, n_surf)?;
        timings.merge(&rec.submit()?);
        stats.cube_weight_evals += n_surf;
        let n_vd = read_u32(&vd_scan, n_surf)? as u64;
        let vd_pos = gpu.buffer_in(b, "dual vertices", n_vd.max(1) * 16)?;
        let vd_cube = gpu.buffer_in(b, "dual vertex cube", n_vd.max(1) * 4)?;
        let mut rec = gpu.record("dual vertices");
        rec.dispatch(
            &kernel_def!(flexicubes::dual_vertices),
            &[
                lat.bricks.all(),
                lat.brick_slot.all(),
                lat.axes.all(),
                self.lsdf.all(),
                self.vdef.all(),
                self.dmc.all(),
                surf_cubes.all(),
                weights.all(),
                surf_case.all(),
                vd_scan.all(),
                vd_pos.all(),
                vd_cube.all(),
            ],
            &ps,
            n_surf,
        )?;
        rec.dispatch(
            &kernel_def!(flexicubes::count_quads),
            &[
                lat.bricks.all(),
                lat.brick_slot.all(),
                self.lsdf.all(),
                surf_cubes.all(),
                counts.all(),
            ],
            &ps,
            n_surf,
        )?;
        self.scan.record(&mut rec, &counts, &quad_scan, n_surf)?;
        timings.merge(&rec.submit()?);
        let n_quads = read_u32(&quad_scan, n_surf)? as u64;
        let indices = gpu.buffer_in(b, "indices", (n_quads * 6).max(1) * 4)?;
        let normals = gpu.buffer_in(b, "normals", n_vd.max(1) * 16)?;
        let quad_bindings = |out| {
            [
                lat.bricks.all(),
                lat.brick_slot.all(),
                self.lsdf.all(),
                self.dmc.all(),
                surf_cubes.all(),
                self.cube_surf.all(),
                surf_case.all(),
                vd_scan.all(),
                vd_pos.all(),
                out,
            ]
        };
        let mut rec = gpu.record("quads");
        rec.dispatch(
            &kernel_def!(flexicubes::emit_quads),
            &{
                let mut v = quad_bindings(quad_scan.all()).to_vec();
                v.push(indices.all());
                v
            },
            &ps,
            n_surf,
        )?;
        rec.dispatch(
            &kernel_def!(flexicubes::vertex_normals),
            &{
                let mut v = quad_bindings(vd_cube.all()).to_vec();
                v.push(normals.all());
                v
            },
            &lat.params.items(0, n_vd),
            n_vd,
        )?;
        timings.merge(&rec.submit()?);
        stats.stage("extract", t0, &timings);

        // Colours: the field's rgb at the final vertex positions, as the reference does.
        let t0 = Instant::now();
        let mut timings = Timings::default();
        let mut colors = Vec::with_capacity(n_vd as usize);
        let mut done = 0u64;
        while done < n_vd {
            let n = (n_vd - done).min(BATCH_POINTS);
            let mut rec = gpu.record("vertex colours");
            rec.copy(&vd_pos, done * 16, self.points, 0, n * 16)?;
            self.field
                .record_points(&mut rec, self.points.all(), self.samples.all(), n as u32)?;
            timings.merge(&rec.submit()?);
            let s: Vec<FieldSample> = self.samples.read(0, n as usize)?;
            colors.extend(s.iter().map(|s| super::rules::vertex_color(s.rgb)));
            done += n;
            stats.field_evals += n;
        }
        stats.stage("colors", t0, &timings);

        let pos: Vec<[f32; 4]> = vd_pos.read(0, n_vd as usize)?;
        let nrm: Vec<[f32; 4]> = normals.read(0, n_vd as usize)?;
        let indices: Vec<u32> = indices.read(0, (n_quads * 6) as usize)?;
        let mesh = Mesh {
            positions: pos.iter().map(|p| [p[0], p[1], p[2]]).collect(),
            normals: nrm.iter().map(|n| [n[0], n[1], n[2]]).collect(),
            colors,
            indices,
        };
        Ok(LayerMesh { layer, mesh, empty })
    }
}
