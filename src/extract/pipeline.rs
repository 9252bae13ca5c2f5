//! The extraction on the GPU: coarse-to-fine proposal on a sparse brick lattice, per-layer SDFs and
//! FlexiCubes, all as recorded submissions of the kernels in `shaders/`.
//!
//! Storage is sparse at fine resolution: the fine lattice is cut into 8x8x8-vertex bricks; only bricks the
//! proposal marks are stored and evaluated (every vertex of an active brick is evaluated, so the active set
//! is the nearest-upsampled, 3x3x3-dilated coarse mask rounded up to whole bricks). Dense mode marks every
//! brick and runs the same code, which is how the two are compared.

use super::options::{
    validate, ExtractOptions, ExtractStats, Extraction, LayerMesh, Progress, Stage, BYTES_PER_SLOT,
};
use crate::field::{DeviceField, Field, FieldSample, Layer, N_CUBE_WEIGHTS};
use crate::gpu::{Budget, Buffer, Gpu, Timings};
use crate::kernels::lattice::{
    brick_dims, coarse_dims, LatticeBuffers, LatticeParams, BRICK_VERTS,
};
use crate::kernels::scan::Scan;
use crate::kernels::{brick_samples, flexicubes, layer_sdf, proposal};
use crate::mesh::Mesh;
use crate::{Error, Result};
use std::sync::Arc;
use std::time::Instant;

/// Points evaluated per field submission (bounded so point and sample buffers stay small).
const BATCH_POINTS: u64 = 1 << 20;

/// Points per field submission on `gpu`: [`BATCH_POINTS`], or fewer whole bricks where the device binds
/// less than a full batch of samples.
fn batch_points(max_binding: u64) -> Result<u64> {
    let per_point = (std::mem::size_of::<FieldSample>() as u64).max(16);
    let batch = (max_binding / per_point / BRICK_VERTS * BRICK_VERTS).min(BATCH_POINTS);
    if batch == 0 {
        return Err(Error::OverBudget(format!(
            "one brick's {BRICK_VERTS} field samples need {} bytes in one binding; the device binds at most {max_binding} bytes",
            BRICK_VERTS * per_point
        )));
    }
    Ok(batch)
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

    fn buffers(&self) -> LatticeBuffers<'_> {
        LatticeBuffers {
            axes: &self.axes,
            bricks: &self.bricks,
            brick_slot: &self.brick_slot,
        }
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

/// Everything about `opts` that can be refused before any field is evaluated on `gpu`: the options
/// themselves, and a dense extraction's budget and binding sizes. The pipeline calls it before running the
/// network, so a request that cannot be extracted fails in milliseconds, not after the forward pass.
pub fn preflight(gpu: &Gpu, opts: &ExtractOptions) -> Result<()> {
    validate(opts)?;
    super::rules::check_dense_budget(opts)?;
    let max_binding = gpu.max_binding_bytes();
    let batch = batch_points(max_binding)?;
    // What the proposal allocates whatever the field: per-brick and per-coarse-vertex arrays (each one
    // binding) and the point batch.
    let grid = &opts.grid;
    let total_bricks: u64 = brick_dims(grid.res).iter().map(|&n| n as u64).product();
    let n_coarse: u64 = if opts.coarse_to_fine {
        coarse_dims(grid.res).iter().map(|&n| n as u64).product()
    } else {
        0
    };
    let arrays = [
        ("brick scan", (total_bricks + 1) * 4),
        ("coarse flags", n_coarse * 4),
    ];
    for (name, bytes) in arrays {
        if bytes > max_binding {
            return Err(Error::OverBudget(format!(
                "grid {}x{}x{} needs {bytes} bytes in one binding ({name}); the device binds at most {max_binding} bytes",
                grid.res[0], grid.res[1], grid.res[2]
            )));
        }
    }
    let fixed = (grid.res.iter().map(|&r| r as u64 + 1).sum::<u64>()) * 4
        + total_bricks * 4 * 3
        + 4
        + n_coarse * 4
        + batch * (16 + std::mem::size_of::<FieldSample>() as u64);
    if fixed > opts.memory_budget {
        return Err(Error::OverBudget(format!(
            "the proposal on grid {}x{}x{} needs at least {fixed} bytes of device memory, over the budget of {} bytes",
            grid.res[0], grid.res[1], grid.res[2], opts.memory_budget
        )));
    }
    if !opts.coarse_to_fine {
        // The 16-byte vertex arrays are split across bindings (see `split`); the 4-byte ones are not.
        let per_binding = total_bricks * BRICK_VERTS * 4;
        if per_binding > max_binding {
            return Err(Error::OverBudget(format!(
                "dense extraction of grid {}x{}x{} needs {per_binding} bytes in one binding (level sdf); the device binds at most {max_binding} bytes (use coarse-to-fine)",
                grid.res[0], grid.res[1], grid.res[2]
            )));
        }
    }
    Ok(())
}

/// Extracts the requested layers of `field` on the GPU.
pub fn extract(
    gpu: &Gpu,
    field: &dyn Field,
    opts: &ExtractOptions,
    mut progress: Progress<'_>,
) -> Result<Extraction> {
    preflight(gpu, opts)?;
    let grid = &opts.grid;
    let budget = Budget::new(opts.memory_budget);
    let max_binding = gpu.max_binding_bytes();
    let batch = batch_points(max_binding)?;
    let mut stats = ExtractStats::default();
    let nb = brick_dims(grid.res);
    stats.total_bricks = nb.iter().map(|&n| n as u64).product();
    let dev_field = field.device(gpu)?;
    let dev_field: &dyn DeviceField = dev_field.as_ref();
    let mut params = LatticeParams::new(grid.res, nb);
    params.dense = u32::from(!opts.coarse_to_fine);
    let axes = gpu.buffer_from_in(&budget, "grid axes", &grid.axis_table())?;
    let brick_flags = gpu.buffer_in(&budget, "brick flags", stats.total_bricks * 4)?;
    let brick_scan = gpu.buffer_in(&budget, "brick scan", (stats.total_bricks + 1) * 4)?;
    let brick_slot = gpu.buffer_in(&budget, "brick slot", stats.total_bricks * 4)?;
    let points = gpu.buffer_in(&budget, "field points", batch * 16)?;
    let samples = gpu.buffer_in(
        &budget,
        "field samples",
        batch * std::mem::size_of::<FieldSample>() as u64,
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
            let n = (n_coarse - done).min(batch);
            let p = params.items(done, n);
            let mut rec = gpu.record("coarse field");
            proposal::record_coarse_points(&mut rec, &p, &axes, &points)?;
            dev_field.record_points(&mut rec, points.all(), samples.all(), n as u32)?;
            proposal::record_coarse_inside(&mut rec, &p, &samples, &coarse_flags)?;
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
        proposal::record_mark_bricks(
            &mut rec,
            &params.items(0, stats.total_bricks),
            &coarse_flags,
            &brick_flags,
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
    proposal::record_compact_bricks(
        &mut rec,
        &params.items(0, stats.total_bricks),
        &brick_flags,
        &brick_scan,
        &bricks,
        &brick_slot,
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
    if slots * 4 > max_binding {
        return Err(Error::OverBudget(format!(
            "{n_active} active bricks need {} bytes in one binding (level sdf); the device binds at most {max_binding} bytes",
            slots * 4
        )));
    }
    let active: Vec<u32> = lat.bricks.read(0, n_active as usize)?;
    let chunks = super::split::plan(&active, nb, max_binding)?;
    stats.lattice_chunks = chunks.len() as u64;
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
        let n = (slots - done).min(batch);
        let mut p = lat.params.items(done, n);
        p.aux0 = done as u32;
        let mut rec = gpu.record("fine field");
        brick_samples::record_brick_points(&mut rec, &p, &lat.buffers(), &points)?;
        dev_field.record_points(&mut rec, points.all(), samples.all(), n as u32)?;
        brick_samples::record_scatter_samples(
            &mut rec,
            &p,
            &lat.buffers(),
            &samples,
            &vsdf,
            vsem.slice(done * 16, n * 16)?,
            vdef.slice(done * 16, n * 16)?,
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
        chunks: &chunks,
        batch,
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
    chunks: &'r [super::split::Chunk],
    batch: u64,
}

/// The window of `chunk` in a per-vertex array of `bytes` per vertex, and its first storage index.
fn window<'b>(
    buf: &'b Buffer,
    chunk: &super::split::Chunk,
    bytes: u64,
) -> Result<(crate::gpu::BufferSlice<'b>, u32)> {
    let first = chunk.win_first * BRICK_VERTS;
    let n = chunk.window_bricks() * BRICK_VERTS;
    Ok((buf.slice(first * bytes, n.max(1) * bytes)?, first as u32))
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
        let lb = lat.buffers();
        let slots = lat.slots();
        let dense = !opts.coarse_to_fine;
        let t0 = Instant::now();
        let mut timings = Timings::default();
        let mut p = lat.params.items(0, slots);
        p.level = layer.level();
        self.counters.write(0, &[0u32, 0, u32::MAX, 0])?;
        let mut rec = gpu.record("layer sdf");
        for chunk in self.chunks {
            let (vsem, w) = window(self.vsem, chunk, 16)?;
            let mut cp = lat.params.items(
                chunk.first * BRICK_VERTS,
                (chunk.end - chunk.first) * BRICK_VERTS,
            );
            cp.level = p.level;
            cp.aux0 = w;
            layer_sdf::record_layer_sdf(
                &mut rec,
                &cp,
                &lb,
                self.vsdf,
                vsem,
                self.lsdf,
                self.counters,
            )?;
        }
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
            layer_sdf::record_empty_fix(&mut rec, &fp, &lb, self.lsdf)?;
            timings.merge(&rec.submit()?);
        }

        // Surface cubes.
        let mut rec = gpu.record("surface cubes");
        flexicubes::record_surface_cubes(&mut rec, &p, &lb, self.lsdf, self.surf_flags)?;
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
        flexicubes::record_compact_cubes(
            &mut rec,
            &p,
            &lb,
            self.surf_flags,
            self.surf_scan,
            &surf_cubes,
            self.cube_surf,
            &surf_ids,
        )?;
        self.field.record_cube_weights(
            &mut rec,
            &opts.grid,
            surf_ids.all(),
            &weights,
            n_surf as u32,
        )?;
        flexicubes::record_count_vd(
            &mut rec,
            &ps,
            &lb,
            self.lsdf,
            self.dmc,
            &surf_cubes,
            &surf_case,
            &counts,
        )?;
        self.scan.record(&mut rec, &counts, &vd_scan, n_surf)?;
        timings.merge(&rec.submit()?);
        stats.cube_weight_evals += n_surf;
        let n_vd = read_u32(&vd_scan, n_surf)? as u64;
        let vd_pos = gpu.buffer_in(b, "dual vertices", n_vd.max(1) * 16)?;
        let vd_cube = gpu.buffer_in(b, "dual vertex cube", n_vd.max(1) * 4)?;
        // Surface cubes are in slot order: a chunk's cubes are those between the scan at its bounds.
        let surf_at = |brick: u64| -> Result<u64> {
            match brick {
                0 => Ok(0),
                b if b == lat.n_bricks => Ok(n_surf),
                b => Ok(read_u32(self.surf_scan, b * BRICK_VERTS)? as u64),
            }
        };
        let mut bounds = Vec::with_capacity(self.chunks.len());
        for chunk in self.chunks {
            bounds.push((surf_at(chunk.first)?, surf_at(chunk.end)?));
        }
        let mut rec = gpu.record("dual vertices");
        for (chunk, &(k0, k1)) in self.chunks.iter().zip(&bounds) {
            if k1 == k0 {
                continue;
            }
            let (vdef, w) = window(self.vdef, chunk, 16)?;
            let mut cp = lat.params.items(k0, k1 - k0);
            cp.aux0 = w;
            flexicubes::record_dual_vertices(
                &mut rec,
                &cp,
                &lb,
                self.lsdf,
                vdef,
                self.dmc,
                &surf_cubes,
                &weights,
                &surf_case,
                &vd_scan,
                &vd_pos,
                &vd_cube,
            )?;
        }
        flexicubes::record_count_quads(&mut rec, &ps, &lb, self.lsdf, &surf_cubes, &counts)?;
        self.scan.record(&mut rec, &counts, &quad_scan, n_surf)?;
        timings.merge(&rec.submit()?);
        let n_quads = read_u32(&quad_scan, n_surf)? as u64;
        let indices = gpu.buffer_in(b, "indices", (n_quads * 6).max(1) * 4)?;
        let normals = gpu.buffer_in(b, "normals", n_vd.max(1) * 16)?;
        let mut rec = gpu.record("quads");
        flexicubes::record_emit_quads(
            &mut rec,
            &ps,
            &lb,
            self.lsdf,
            self.dmc,
            &surf_cubes,
            self.cube_surf,
            &surf_case,
            &vd_scan,
            &vd_pos,
            &quad_scan,
            &indices,
        )?;
        flexicubes::record_vertex_normals(
            &mut rec,
            &lat.params.items(0, n_vd),
            &lb,
            self.lsdf,
            self.dmc,
            &surf_cubes,
            self.cube_surf,
            &surf_case,
            &vd_scan,
            &vd_pos,
            &vd_cube,
            &normals,
        )?;
        timings.merge(&rec.submit()?);
        stats.stage("extract", t0, &timings);

        // Colours: the field's rgb at the final vertex positions, as the reference does.
        let t0 = Instant::now();
        let mut timings = Timings::default();
        let mut colors = Vec::with_capacity(n_vd as usize);
        let mut done = 0u64;
        while done < n_vd {
            let n = (n_vd - done).min(self.batch);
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
            uvs: Vec::new(),
            weld: Vec::new(),
        };
        Ok(LayerMesh { layer, mesh, empty })
    }
}
