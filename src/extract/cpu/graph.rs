//! The extraction graph of [`crate::extract::pipeline::extract`] on the CPU: the same stages over the same
//! arrays, each GPU dispatch replaced by its kernel's CPU port ([`crate::kernels::cpu`]), the device field
//! by [`Field::eval_points_cpu`] / [`Field::cube_weights_cpu`] and the GPU scan by
//! [`crate::kernels::cpu::scan::scan`]. Outputs (order included) match the GPU's, which is what the
//! CPU-vs-GPU tests check.

use crate::extract::dmc_table::DmcTable;
use crate::extract::options::{validate, ExtractOptions, ExtractStats, Extraction, LayerMesh};
use crate::extract::rules;
use crate::field::Layer;
use crate::field::{Field, FieldSample, N_CUBE_WEIGHTS};
use crate::kernels::cpu::lattice::{xyz, Lattice};
use crate::kernels::cpu::scan::scan;
use crate::kernels::cpu::{brick_samples, flexicubes, layer_sdf, proposal};
use crate::kernels::lattice::{brick_dims, coarse_dims, LatticeParams, BRICK_VERTS};
use crate::mesh::Mesh;
use crate::{Error, Result};

/// Points per field call (the GPU's batch size; results do not depend on it).
const BATCH_POINTS: u64 = 1 << 20;

/// Evaluates `field` at the xyz of `points`.
fn eval(field: &dyn Field, points: &[[f32; 4]]) -> Vec<FieldSample> {
    let p: Vec<[f32; 3]> = points.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let mut out = vec![FieldSample::default(); p.len()];
    field.eval_points_cpu(&p, &mut out);
    out
}

/// A u64 count as a slice length; the counts are bounded by [`validate`]'s vertex limit.
fn len(n: u64) -> Result<usize> {
    usize::try_from(n).map_err(|_| Error::invalid(format!("{n} items do not fit in memory")))
}

/// Extracts the requested layers of `field` on the CPU, exactly as the GPU pipeline does.
pub fn extract_cpu(field: &dyn Field, opts: &ExtractOptions) -> Result<Extraction> {
    validate(opts)?;
    rules::check_dense_budget(opts)?;
    let grid = &opts.grid;
    let mut stats = ExtractStats::default();
    let nb = brick_dims(grid.res);
    stats.total_bricks = nb.iter().map(|&n| n as u64).product();
    let total = len(stats.total_bricks)?;
    let mut params = LatticeParams::new(grid.res, nb);
    params.dense = u32::from(!opts.coarse_to_fine);
    let axes = grid.axis_table();

    // Proposal: coarse field, inside flags, dilation + upsampling to bricks.
    let mut brick_flags = vec![0u32; total];
    if opts.coarse_to_fine {
        let cd = coarse_dims(grid.res);
        let n_coarse = cd.iter().map(|&n| n as u64).product::<u64>();
        params.cres_x = cd[0];
        params.cres_y = cd[1];
        params.cres_z = cd[2];
        params.margin = rules::proposal_margin(opts);
        let mut coarse_flags = vec![0u32; len(n_coarse)?];
        let mut done = 0u64;
        while done < n_coarse {
            let n = (n_coarse - done).min(BATCH_POINTS);
            let p = params.items(done, n);
            let mut points = vec![[0.0f32; 4]; len(n)?];
            proposal::coarse_points(&p, &axes, &mut points);
            let samples = eval(field, &points);
            proposal::coarse_inside(&p, &samples, &mut coarse_flags);
            done += n;
            stats.field_evals += n;
        }
        proposal::mark_bricks(
            &params.items(0, stats.total_bricks),
            &coarse_flags,
            &mut brick_flags,
        );
    } else {
        brick_flags.fill(1);
    }
    let brick_scan = scan(&brick_flags);
    let n_active = brick_scan[total] as u64;
    stats.active_bricks = n_active;
    let mut bricks = vec![0u32; len(n_active.max(1))?];
    let mut brick_slot = vec![0u32; total];
    proposal::compact_bricks(
        &params.items(0, stats.total_bricks),
        &brick_flags,
        &brick_scan,
        &mut bricks,
        &mut brick_slot,
    );
    let lat = Lattice {
        params,
        bricks: &bricks,
        brick_slot: &brick_slot,
        axes: &axes,
    };
    let slots = n_active * BRICK_VERTS;
    let n_slots = len(slots.max(1))?;

    // Fine field on the active bricks.
    let mut vsdf = vec![0.0f32; n_slots];
    let mut vsem = vec![[0.0f32; 4]; n_slots];
    let mut vdef = vec![[0.0f32; 4]; n_slots];
    let mut done = 0u64;
    while done < slots {
        let n = (slots - done).min(BATCH_POINTS);
        let l = lat.with(params.items(done, n));
        let mut points = vec![[0.0f32; 4]; len(n)?];
        brick_samples::brick_points(&l, &mut points);
        let samples = eval(field, &points);
        brick_samples::scatter_samples(&l, &samples, &mut vsdf, &mut vsem, &mut vdef);
        done += n;
        stats.field_evals += n;
    }

    let dmc = DmcTable::reference().packed();
    let store = Store {
        lat,
        slots,
        vsdf: &vsdf,
        vsem: &vsem,
        vdef: &vdef,
        dmc: &dmc,
        field,
    };
    let mut layers = Vec::with_capacity(opts.layers.len());
    for &layer in &opts.layers {
        layers.push(store.layer(layer, opts, &mut stats)?);
    }
    Ok(Extraction { layers, stats })
}

/// The per-vertex storage that lives across the per-layer passes.
struct Store<'s> {
    lat: Lattice<'s>,
    /// Stored vertex slots (`bricks` holds one placeholder entry when no brick is active).
    slots: u64,
    vsdf: &'s [f32],
    vsem: &'s [[f32; 4]],
    vdef: &'s [[f32; 4]],
    dmc: &'s [u32],
    field: &'s dyn Field,
}

impl Store<'_> {
    fn layer(
        &self,
        layer: Layer,
        opts: &ExtractOptions,
        stats: &mut ExtractStats,
    ) -> Result<LayerMesh> {
        let lat = &self.lat;
        let slots = self.slots;
        let n_slots = len(slots.max(1))?;
        let dense = !opts.coarse_to_fine;
        let mut p = lat.params.items(0, slots);
        p.level = layer.level();
        let l = lat.with(p);
        let mut lsdf = vec![0.0f32; n_slots];
        let mut c = [0u32, 0, u32::MAX, 0];
        layer_sdf::layer_sdf(&l, self.vsdf, self.vsem, &mut lsdf, &mut c);
        let empty = rules::layer_is_empty(
            &opts.grid,
            c[0],
            c[1],
            stats.active_bricks,
            stats.total_bricks,
        );
        let empty_mesh = |empty| LayerMesh {
            layer,
            mesh: Mesh::default(),
            empty,
        };
        if empty {
            if !(dense && opts.reference_empty_fix) {
                return Ok(empty_mesh(true));
            }
            let mut fp = p;
            (fp.aux0, fp.aux1) = rules::empty_fix_words(c[2], c[3]);
            layer_sdf::empty_fix(&lat.with(fp), &mut lsdf);
        }

        // Surface cubes.
        let surf = flexicubes::Surface {
            lat: l,
            lsdf: &lsdf,
            dmc: self.dmc,
        };
        let mut surf_flags = vec![0u32; n_slots];
        flexicubes::surface_cubes(&surf, &mut surf_flags);
        let surf_scan = scan(&surf_flags[..len(slots)?]);
        let n_surf = surf_scan[len(slots)?] as u64;
        if n_surf == 0 {
            return Ok(empty_mesh(empty));
        }
        let ns = len(n_surf)?;
        let mut surf_cubes = vec![0u32; ns];
        let mut cube_surf = vec![0u32; n_slots];
        let mut surf_ids = vec![0u32; ns];
        flexicubes::compact_cubes(
            &l,
            &surf_flags,
            &surf_scan,
            &mut surf_cubes,
            &mut cube_surf,
            &mut surf_ids,
        );
        let mut rows = vec![[0.0f32; N_CUBE_WEIGHTS]; ns];
        self.field
            .cube_weights_cpu(&opts.grid, &surf_ids, &mut rows);
        stats.cube_weight_evals += n_surf;
        let weights = rows.as_flattened();
        let ps = lat.params.items(0, n_surf);
        let surf = flexicubes::Surface {
            lat: lat.with(ps),
            ..surf
        };
        let mut surf_case = vec![0u32; ns];
        let mut counts = vec![0u32; ns];
        flexicubes::count_vd(&surf, &surf_cubes, &mut surf_case, &mut counts);
        let vd_scan = scan(&counts);
        let n_vd = vd_scan[ns] as u64;
        let nv = len(n_vd)?;
        let mut vd_pos = vec![[0.0f32; 4]; nv.max(1)];
        let mut vd_cube = vec![0u32; nv.max(1)];
        flexicubes::dual_vertices(
            &surf,
            self.vdef,
            &surf_cubes,
            weights,
            &surf_case,
            &vd_scan,
            &mut vd_pos,
            &mut vd_cube,
        );
        flexicubes::count_quads(&surf, &surf_cubes, &mut counts);
        let quad_scan = scan(&counts);
        let n_quads = quad_scan[ns] as u64;
        let mut indices = vec![0u32; len(n_quads * 6)?];
        let q = flexicubes::Quads {
            surf,
            surf_cubes: &surf_cubes,
            cube_surf: &cube_surf,
            surf_case: &surf_case,
            vd_scan: &vd_scan,
            vd_pos: &vd_pos,
        };
        flexicubes::emit_quads(&q, &quad_scan, &mut indices);
        let mut normals = vec![[0.0f32; 4]; nv.max(1)];
        let qn = flexicubes::Quads {
            surf: flexicubes::Surface {
                lat: lat.with(lat.params.items(0, n_vd)),
                ..surf
            },
            ..q
        };
        flexicubes::vertex_normals(&qn, &vd_cube, &mut normals);

        // Colours: the field's rgb at the final vertex positions, as the reference does.
        let vd_pos = &vd_pos[..nv];
        let samples = eval(self.field, vd_pos);
        stats.field_evals += n_vd;
        let mesh = Mesh {
            positions: vd_pos.iter().map(|&p| xyz(p).to_array()).collect(),
            normals: normals[..nv].iter().map(|&n| xyz(n).to_array()).collect(),
            colors: samples.iter().map(|s| rules::vertex_color(s.rgb)).collect(),
            indices,
            uvs: Vec::new(),
            weld: Vec::new(),
        };
        Ok(LayerMesh { layer, mesh, empty })
    }
}
