//! CPU reference of `shaders/layer_sdf.wgsl`: the per-layer SDF on the sparse brick storage, the
//! empty-shape counters and the dense empty-shape fix.
//!
//! The level formula and the argmax are the dense reference's ([`crate::extract::cpu::layer_sdf`]), so the
//! two cannot drift apart; what is kernel-specific here is the sparse addressing (an unevaluated neighbour
//! is never of the layer's class) and the counters.

use super::lattice::Lattice;
use crate::extract::cpu::layer_sdf::{argmax, equivalent_sdf, restore_class};
use crate::field::Layer;
use glam::IVec3;

/// `is_class`: whether lattice vertex `v` is stored and its argmax class is `cls`.
fn is_class(lat: &Lattice<'_>, vsem: &[[f32; 4]], v: IVec3, cls: usize) -> bool {
    let s = lat.vertex_slot(v);
    if s == super::lattice::NONE {
        return false;
    }
    argmax(&vsem[s as usize]) == cls
}

/// `order_key`: a u32 whose unsigned order is the float order (for atomic min/max of floats).
pub fn order_key(f: f32) -> u32 {
    let b = f.to_bits();
    if b & 0x8000_0000 != 0 {
        return !b;
    }
    b | 0x8000_0000
}

/// `is_interior`: the interior `[1:-1, 1:-1, 1:-1]` the empty-shape test looks at.
fn is_interior(lat: &Lattice<'_>, v: IVec3) -> bool {
    let p = &lat.params;
    v.cmpge(IVec3::ONE).all()
        && v.x < p.res_x as i32
        && v.y < p.res_y as i32
        && v.z < p.res_z as i32
}

/// `layer_sdf`: level `params.level`'s sdf of slots `base..base+count`, with the counters
/// `[#interior > 0, #interior < 0, order_key min, order_key max]` updated as the WGSL's atomics do.
/// Levels above 4 are never dispatched (there are five layers); the port keeps the raw sdf for them.
pub fn layer_sdf(
    lat: &Lattice<'_>,
    vsdf: &[f32],
    vsem: &[[f32; 4]],
    lsdf: &mut [f32],
    counters: &mut [u32; 4],
) {
    let params = &lat.params;
    for t in 0..params.count {
        let s = (params.base + t) as usize;
        let v = lat.slot_vertex(s as u32);
        if !lat.in_lattice(v) {
            lsdf[s] = 1.0;
            continue;
        }
        let f = vsdf[s];
        let p = vsem[s];
        let mut l = f;
        if let Some(layer) = Layer::from_level(params.level).filter(|&l| l != Layer::Whole) {
            l = equivalent_sdf(layer, f, &p);
            if let Some(cls) = restore_class(layer) {
                let hit = is_class(lat, vsem, v, cls)
                    || is_class(lat, vsem, v + IVec3::X, cls)
                    || is_class(lat, vsem, v - IVec3::X, cls)
                    || is_class(lat, vsem, v + IVec3::Y, cls)
                    || is_class(lat, vsem, v - IVec3::Y, cls)
                    || is_class(lat, vsem, v + IVec3::Z, cls)
                    || is_class(lat, vsem, v - IVec3::Z, cls);
                if hit {
                    l = f;
                }
            }
        }
        lsdf[s] = l;
        if is_interior(lat, v) {
            if l > 0.0 {
                counters[0] = counters[0].wrapping_add(1);
            } else if l < 0.0 {
                counters[1] = counters[1].wrapping_add(1);
            }
        }
        counters[2] = counters[2].min(order_key(l));
        counters[3] = counters[3].max(order_key(l));
    }
}

/// `empty_fix`: the reference's empty-shape fix on a dense lattice: the centre vertex (`res/2+1` per
/// axis) gets `aux0`, the two-vertex-thick boundary shell `aux1` (both f32 bits); an exact 0 leaves the
/// old value and the shell wins over the centre, as in the reference.
pub fn empty_fix(lat: &Lattice<'_>, lsdf: &mut [f32]) {
    let params = &lat.params;
    for t in 0..params.count {
        let s = (params.base + t) as usize;
        let v = lat.slot_vertex(s as u32);
        if !lat.in_lattice(v) {
            continue;
        }
        let res = IVec3::new(
            params.res_x as i32,
            params.res_y as i32,
            params.res_z as i32,
        );
        let centre = f32::from_bits(params.aux0);
        let shell = f32::from_bits(params.aux1);
        // The reference writes the centre, then the shell (which wins where the centre lies in it), each
        // through a `new == 0` mask: an update that is exactly 0 is not written.
        if (v.cmplt(IVec3::splat(2)).any() || v.cmpgt(res - IVec3::splat(2)).any()) && shell != 0.0
        {
            lsdf[s] = shell;
        } else if v == res / 2 + IVec3::ONE && centre != 0.0 {
            lsdf[s] = centre;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::extract::cpu::layer_sdf::apply_empty_fix;
    use crate::field::GridSpec;
    use crate::extract::rules::empty_fix_words;
    use crate::kernels::lattice::{axis_table, brick_dims, LatticeParams, BRICK_VERTS};

    /// Runs the port's counters and `empty_fix` on a dense brick lattice holding `sdf` (vertex order) and
    /// returns the fixed values in vertex order.
    fn port_fix(grid: &GridSpec, sdf: &[f32]) -> Vec<f32> {
        let nb = brick_dims(grid);
        let n_bricks: u32 = nb.iter().product();
        let bricks: Vec<u32> = (0..n_bricks).collect();
        let axes = axis_table(grid);
        let slots = n_bricks as u64 * BRICK_VERTS;
        let base = LatticeParams::new(grid, nb).items(0, slots);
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
        layer_sdf(&lat, &vsdf, &vsem, &mut lsdf, &mut c);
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
