//! Decisions of the extraction graph that do not depend on where it runs, shared by the GPU driver
//! ([`super::pipeline`]) and its CPU port ([`super::cpu::graph`]) so the two cannot drift apart.

use super::options::{dense_bytes, ExtractOptions};
use crate::field::GridSpec;
use crate::{Error, Result};

/// The proposal threshold in model units: `margin_voxels` coarse voxels, a coarse voxel being two fine
/// voxels of the grid's coarsest axis (conservative for distance-like fields on anisotropic grids).
pub fn proposal_margin(opts: &ExtractOptions) -> f32 {
    let grid = &opts.grid;
    let voxel = (0..3)
        .map(|a| grid.scale[a] / grid.res[a] as f32 * 2.0)
        .fold(0.0f32, f32::max);
    opts.margin_voxels * voxel
}

/// Refuses a dense extraction whose storage would exceed the memory budget.
pub fn check_dense_budget(opts: &ExtractOptions) -> Result<()> {
    if opts.coarse_to_fine {
        return Ok(());
    }
    let grid = &opts.grid;
    let need = dense_bytes(grid);
    if need > opts.memory_budget {
        return Err(Error::OverBudget(format!(
            "dense extraction of grid {}x{}x{} needs about {need} bytes of device memory, over the budget of {} bytes (use coarse-to-fine)",
            grid.res[0], grid.res[1], grid.res[2], opts.memory_budget
        )));
    }
    Ok(())
}

/// Whether a layer is the reference's empty shape (its interior has no positive or no negative value),
/// from the `layer_sdf` counters: `pos`/`neg` interior vertices evaluated positive/negative, with
/// `n_active` of `total_bricks` bricks stored. Unevaluated vertices are outside, so a sparse lattice has a
/// positive side wherever an interior vertex was not evaluated.
pub fn layer_is_empty(
    grid: &GridSpec,
    pos: u32,
    neg: u32,
    n_active: u64,
    total_bricks: u64,
) -> bool {
    let r = grid.res;
    let interior = (r[0].saturating_sub(1) as u64)
        * (r[1].saturating_sub(1) as u64)
        * (r[2].saturating_sub(1) as u64);
    let pos_exists = pos > 0 || (n_active < total_bricks && (pos as u64 + neg as u64) < interior);
    neg == 0 || !pos_exists
}

/// Inverse of the `layer_sdf` kernel's `order_key` (the float behind an atomic min/max counter).
pub fn from_order_key(k: u32) -> f32 {
    let b = if k & 0x8000_0000 != 0 {
        k & 0x7fff_ffff
    } else {
        !k
    };
    f32::from_bits(b)
}

/// The `empty_fix` kernel's `(aux0, aux1)` words from the layer's min and max order keys: the centre gets
/// `1 - min`, the boundary shell `-1 - max`.
pub fn empty_fix_words(min_key: u32, max_key: u32) -> (u32, u32) {
    let min = from_order_key(min_key);
    let max = from_order_key(max_key);
    ((1.0f32 - min).to_bits(), (-1.0f32 - max).to_bits())
}

/// A vertex colour from the field's rgb: clamped to [0, 1], alpha 1.
pub fn vertex_color(rgb: [f32; 3]) -> [f32; 4] {
    [
        rgb[0].clamp(0.0, 1.0),
        rgb[1].clamp(0.0, 1.0),
        rgb[2].clamp(0.0, 1.0),
        1.0,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::cpu::layer_sdf::order_key;

    #[test]
    fn order_key_round_trips() {
        for f in [-3.5f32, -0.0, 0.0, 1e-30, 2.0, -1e30] {
            assert_eq!(from_order_key(order_key(f)).to_bits(), f.to_bits());
        }
    }

    #[test]
    fn order_key_orders_like_floats() {
        let v = [-1e30f32, -2.0, -1e-30, 0.0, 1e-30, 3.0, 1e30];
        for w in v.windows(2) {
            assert!(order_key(w[0]) < order_key(w[1]), "{} < {}", w[0], w[1]);
        }
    }

    #[test]
    fn dense_layer_without_negative_or_positive_is_empty() {
        let g = GridSpec::stdgen([4, 4, 4]);
        assert!(layer_is_empty(&g, 27, 0, 1, 1));
        assert!(layer_is_empty(&g, 0, 27, 1, 1));
        assert!(!layer_is_empty(&g, 1, 26, 1, 1));
        // Sparse: unevaluated interior vertices are positive.
        assert!(!layer_is_empty(&g, 0, 20, 1, 2));
        assert!(layer_is_empty(&g, 0, 27, 1, 2));
    }
}
