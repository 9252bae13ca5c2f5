//! The reference's per-layer SDF on a dense lattice, with the cloth/hair restore and the empty-shape fix.
//!
//! For a layer keeping the classes P: `f_P = max(f, max_{s not in P} p_s - max_{s in P} p_s)` (level 0 keeps
//! `f`). Levels 3 (cloth) and 4 (hair) then put the raw `f` back on every vertex whose own argmax class, or
//! that of one of its 6 lattice neighbours, is the layer's class (the reference's conv3d with a 3x3x3 cross,
//! padding 1, `> 0.5`); argmax ties go to the lowest class index, as `torch.argmax` does.
//! Finally the empty-shape fix keeps FlexiCubes from returning nothing: if the interior `[1:-1,1:-1,1:-1]`
//! has no positive or no negative value, the centre vertex gets `1 - min` and the boundary shell
//! `-1 - max` (min/max over the whole field before the fix).

use crate::field::GridSpec;
use crate::field::Layer;
use crate::field::{CLASS_CLOTH, CLASS_HAIR, N_CLASSES};
use crate::{Error, Result};

/// A layer's SDF on the lattice and whether the empty-shape fix changed it.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerSdf {
    /// One value per lattice vertex, in [`GridSpec`] vertex order (FlexiCubes' `s_n`).
    pub sdf: Vec<f32>,
    /// Whether the empty-shape fix fired.
    pub empty_fix_triggered: bool,
}

/// Lowest class index with the largest probability (`torch.argmax` semantics).
pub fn argmax(p: &[f32; N_CLASSES]) -> usize {
    let mut best = 0;
    for c in 1..N_CLASSES {
        if p[c] > p[best] {
            best = c;
        }
    }
    best
}

/// The semantic-equivalent SDF of `layer` before the restore and the fix.
pub fn equivalent_sdf(layer: Layer, f: f32, p: &[f32; N_CLASSES]) -> f32 {
    if layer == Layer::Whole {
        return f;
    }
    let mut kept = f32::NEG_INFINITY;
    let mut dropped = f32::NEG_INFINITY;
    for (c, &pc) in p.iter().enumerate() {
        if layer.keeps(c) {
            kept = kept.max(pc);
        } else {
            dropped = dropped.max(pc);
        }
    }
    f.max(dropped - kept)
}

/// The class whose dilated argmax mask gets the raw sdf back, for the layers that have one.
pub fn restore_class(layer: Layer) -> Option<usize> {
    match layer {
        Layer::Cloth => Some(CLASS_CLOTH),
        Layer::Hair => Some(CLASS_HAIR),
        _ => None,
    }
}

/// Computes `layer`'s SDF from the raw sdf and softmax semantics of every lattice vertex of `grid`.
pub fn layer_sdf(
    grid: &GridSpec,
    sdf: &[f32],
    semantics: &[[f32; N_CLASSES]],
    layer: Layer,
) -> Result<LayerSdf> {
    grid.validate()?;
    let n = grid.n_vertices();
    if sdf.len() as u64 != n || semantics.len() as u64 != n {
        return Err(Error::invalid(format!(
            "layer_sdf: grid {:?} has {n} vertices but got {} sdf values and {} semantics",
            grid.res,
            sdf.len(),
            semantics.len()
        )));
    }
    let mut out: Vec<f32> = sdf
        .iter()
        .zip(semantics)
        .map(|(&f, p)| equivalent_sdf(layer, f, p))
        .collect();

    if let Some(class) = restore_class(layer) {
        let is_class: Vec<bool> = semantics.iter().map(|p| argmax(p) == class).collect();
        let d = grid.vertex_dims();
        for (v, value) in out.iter_mut().enumerate() {
            let i = grid.vertex_coord(v as u64);
            let mut hit = is_class[v];
            for axis in 0..3 {
                for step in [-1i64, 1] {
                    let j = i[axis] as i64 + step;
                    if hit || j < 0 || j >= d[axis] as i64 {
                        continue;
                    }
                    let mut nb = i;
                    nb[axis] = j as u32;
                    hit = is_class[grid.vertex_index(nb) as usize];
                }
            }
            if hit {
                *value = sdf[v];
            }
        }
    }

    let empty_fix_triggered = apply_empty_fix(grid, &mut out);
    Ok(LayerSdf {
        sdf: out,
        empty_fix_triggered,
    })
}

/// The reference's empty-shape fix on a full lattice; returns whether it fired.
pub fn apply_empty_fix(grid: &GridSpec, sdf: &mut [f32]) -> bool {
    let (mut pos, mut neg) = (false, false);
    for (v, &s) in sdf.iter().enumerate() {
        if grid.is_interior_vertex(grid.vertex_coord(v as u64)) {
            pos |= s > 0.0;
            neg |= s < 0.0;
        }
    }
    if pos && neg {
        return false;
    }
    let min = sdf.iter().copied().fold(f32::INFINITY, f32::min);
    let max = sdf.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let center_value = 1.0 - min;
    let boundary_value = -1.0 - max;
    // The reference writes the update through a `new == 0` mask, so an update that is exactly 0 leaves the
    // old value in place; kept for bit-exactness.
    let center = grid.vertex_index(grid.center_vertex()) as usize;
    if center_value != 0.0 {
        sdf[center] = center_value;
    }
    if boundary_value != 0.0 {
        for (v, s) in sdf.iter_mut().enumerate() {
            if grid.is_boundary_vertex(grid.vertex_coord(v as u64)) {
                *s = boundary_value;
            }
        }
    }
    true
}
