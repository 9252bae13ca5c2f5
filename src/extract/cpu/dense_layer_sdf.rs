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
use crate::field::N_CLASSES;
use crate::kernels::cpu::layer_sdf::{argmax, equivalent_sdf, restore_class};
use crate::{Error, Result};

/// A layer's SDF on the lattice and whether the empty-shape fix changed it.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerSdf {
    /// One value per lattice vertex, in [`GridSpec`] vertex order (FlexiCubes' `s_n`).
    pub sdf: Vec<f32>,
    /// Whether the empty-shape fix fired.
    pub empty_fix_triggered: bool,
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
        .map(|(&f, p)| equivalent_sdf(layer.level(), f, p))
        .collect();

    if let Some(class) = restore_class(layer.level()) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::extract::rules::empty_fix_words;
    use crate::kernels::cpu::lattice::Lattice;
    use crate::kernels::cpu::layer_sdf::{empty_fix, layer_sdf as port_layer_sdf};
    use crate::kernels::lattice::{brick_dims, LatticeParams, BRICK_VERTS};
    use glam::IVec3;

    /// Runs the port's counters and `empty_fix` on a dense brick lattice holding `sdf` (vertex order) and
    /// returns the fixed values in vertex order.
    fn port_fix(grid: &GridSpec, sdf: &[f32]) -> Vec<f32> {
        let nb = brick_dims(grid.res);
        let n_bricks: u32 = nb.iter().product();
        let bricks: Vec<u32> = (0..n_bricks).collect();
        let axes = grid.axis_table();
        let slots = n_bricks as u64 * BRICK_VERTS;
        let base = LatticeParams::new(grid.res, nb).items(0, slots);
        let lat = Lattice {
            params: base,
            bricks: &bricks,
            brick_slot: &bricks,
            axes: &axes,
        };
        let mut vsdf = vec![1.0f32; slots as usize];
        for (v, &s) in sdf.iter().enumerate() {
            let i = grid.vertex_coord(v as u64).map(|x| x as i32);
            vsdf[lat.vertex_slot(IVec3::from(i)) as usize] = s;
        }
        let vsem = vec![[0.0f32; 4]; slots as usize];
        let mut lsdf = vec![0.0f32; slots as usize];
        let mut c = [0u32, 0, u32::MAX, 0];
        port_layer_sdf(&lat, &vsdf, &vsem, &mut lsdf, &mut c);
        let mut p = base;
        (p.aux0, p.aux1) = empty_fix_words(c[2], c[3]);
        empty_fix(&lat.with(p), &mut lsdf);
        (0..sdf.len())
            .map(|v| {
                let i = grid.vertex_coord(v as u64).map(|x| x as i32);
                lsdf[lat.vertex_slot(IVec3::from(i)) as usize]
            })
            .collect()
    }

    #[test]
    fn empty_fix_matches_the_dense_reference() {
        // Constant -1 makes the boundary update exactly 0 and constant 1 the centre update (the reference
        // then keeps the old value); an axis of 4 cubes puts the centre inside the boundary shell (the
        // reference's boundary write comes last and wins).
        let cases: [([u32; 3], f32); 5] = [
            ([7, 6, 9], -1.0),
            ([7, 6, 9], 1.0),
            ([7, 6, 9], -0.25),
            ([4, 6, 9], 2.0),
            ([4, 3, 9], -3.0),
        ];
        for (res, value) in cases {
            let grid = GridSpec::stdgen(res);
            let n = grid.n_vertices() as usize;
            // A little variation so min and max differ, keeping the constant's extreme.
            let sdf: Vec<f32> = (0..n)
                .map(|v| value + value.signum() * (v % 5) as f32 * 0.125)
                .collect();
            let mut want = sdf.clone();
            assert!(apply_empty_fix(&grid, &mut want));
            let got = port_fix(&grid, &sdf);
            for v in 0..n {
                assert_eq!(
                    got[v].to_bits(),
                    want[v].to_bits(),
                    "res {res:?} value {value}: vertex {:?}: {} vs reference {}",
                    grid.vertex_coord(v as u64),
                    got[v],
                    want[v]
                );
            }
        }
    }
}
