//! CPU reference of `shaders/layer_sdf.wgsl`: the per-layer SDF on the sparse brick storage, the
//! empty-shape counters and the dense empty-shape fix.
//!
//! The level formula ([`keeps`], [`equivalent_sdf`], [`restore_class`], [`argmax`]) is shared with the dense
//! reference of the extraction (`extract::cpu::dense_layer_sdf`) and with [`crate::field::Layer::keeps`], so
//! none of them can drift apart; what is kernel-specific here is the sparse addressing (an unevaluated
//! neighbour is never of the layer's class) and the counters.

use super::lattice::Lattice;
use crate::kernels::{CLASS_CLOTH, CLASS_HAIR, N_CLASSES};
use glam::IVec3;

/// `keeps`: whether level `level` keeps semantic class `s` (0 hair, 1 and 2 skin, 3 cloth). Levels: 0
/// everything, 1 no hair, 2 body skin, 3 cloth, 4 (and above, never dispatched) hair.
pub fn keeps(level: u32, s: usize) -> bool {
    match level {
        0 => true,
        1 => s != CLASS_HAIR,
        2 => s == 1 || s == 2,
        3 => s == CLASS_CLOTH,
        _ => s == CLASS_HAIR,
    }
}

/// `argmax4`: the lowest class index with the largest probability (`torch.argmax` semantics).
pub fn argmax(p: &[f32; N_CLASSES]) -> usize {
    let mut best = 0;
    for c in 1..N_CLASSES {
        if p[c] > p[best] {
            best = c;
        }
    }
    best
}

/// The semantic-equivalent SDF of level `level` before the restore and the fix:
/// `max(f, max_{s not kept} p_s - max_{s kept} p_s)`; level 0 keeps `f`.
pub fn equivalent_sdf(level: u32, f: f32, p: &[f32; N_CLASSES]) -> f32 {
    if level == 0 {
        return f;
    }
    let mut kept = f32::NEG_INFINITY;
    let mut dropped = f32::NEG_INFINITY;
    for (c, &pc) in p.iter().enumerate() {
        if keeps(level, c) {
            kept = kept.max(pc);
        } else {
            dropped = dropped.max(pc);
        }
    }
    f.max(dropped - kept)
}

/// The class whose dilated argmax mask gets the raw sdf back: cloth for level 3, hair for level 4.
pub fn restore_class(level: u32) -> Option<usize> {
    match level {
        3 => Some(CLASS_CLOTH),
        4 => Some(CLASS_HAIR),
        _ => None,
    }
}

/// `is_class`: whether lattice vertex `v` is stored and its argmax class is `cls`.
/// `vsem` is the window from storage index `params.aux0`.
fn is_class(lat: &Lattice<'_>, vsem: &[[f32; 4]], v: IVec3, cls: usize) -> bool {
    let s = lat.vertex_slot(v);
    if s == super::lattice::NONE {
        return false;
    }
    argmax(&vsem[(s - lat.params.aux0) as usize]) == cls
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
/// `vsem` is a window of the semantics starting at storage index `params.aux0` (0: the whole array); it
/// covers the dispatched slots and their 6-neighbours.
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
        let p = vsem[s - params.aux0 as usize];
        let mut l = f;
        if params.level != 0 {
            l = equivalent_sdf(params.level, f, &p);
            if let Some(cls) = restore_class(params.level) {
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
