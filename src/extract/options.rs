//! What to extract and what an extraction returns, shared by the GPU driver ([`super::pipeline`]) and its
//! CPU port ([`super::cpu::graph`]).

use crate::field::{GridSpec, Layer};
use crate::gpu::Timings;
use crate::kernels::lattice::{brick_dims, BRICK_VERTS};
use crate::mesh::Mesh;
use crate::{Error, Result};
use std::time::Instant;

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
    /// The canonicalization diffusion (picture -> A-pose), before the network.
    Canonicalize = 6,
    /// The multi-view diffusion (A-pose -> six views), before the network.
    Multiview = 7,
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
    /// Chunks the lattice's 16-byte vertex arrays were split into to fit the device's storage binding (1
    /// when they fit one binding; see [`super::split`]).
    pub lattice_chunks: u64,
}

impl ExtractStats {
    pub(crate) fn stage(&mut self, name: &'static str, t0: Instant, gpu: &Timings) {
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
pub(crate) const BYTES_PER_SLOT: u64 = 4 + 16 + 16 + 4 + 4 + 4 + 4 + 4;

/// Estimated device bytes of a dense extraction of `grid` (what dense mode would allocate up front).
pub fn dense_bytes(grid: &GridSpec) -> u64 {
    let nb = brick_dims(grid.res);
    nb.iter().map(|&n| n as u64).product::<u64>() * BRICK_VERTS * BYTES_PER_SLOT
}
