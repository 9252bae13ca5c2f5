//! CPU reference of `shaders/layer_sdf.wgsl`: the per-layer SDF on the sparse brick storage, the
//! empty-shape counters and the dense empty-shape fix.
//!
//! The level formula and the argmax are the dense reference's ([`crate::extract::cpu::layer_sdf`]), so the
//! two cannot drift apart; what is kernel-specific here is the sparse addressing (an unevaluated neighbour
//! is never of the layer's class) and the counters.

use super::lattice::Lattice;
use crate::extract::cpu::layer_sdf::{argmax, equivalent_sdf, restore_class};
use crate::extract::mesh::Layer;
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
/// axis) gets `aux0`, the two-vertex-thick boundary shell `aux1` (both f32 bits).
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
        if v == res / 2 + IVec3::ONE {
            lsdf[s] = f32::from_bits(params.aux0);
        } else if v.cmplt(IVec3::splat(2)).any() || v.cmpgt(res - IVec3::splat(2)).any() {
            lsdf[s] = f32::from_bits(params.aux1);
        }
    }
}
