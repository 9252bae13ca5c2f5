//! CPU reference of `shaders/brick_samples.wgsl`: the points of a batch of brick vertices and the scatter
//! of the field's samples into per-vertex storage.

use super::lattice::{vec4, Lattice};
use crate::kernels::FieldSample;

/// `brick_points`: points of storage slots `base..base+count` (vertices past the lattice edge get the
/// clamped position).
pub fn brick_points(lat: &Lattice<'_>, points: &mut [[f32; 4]]) {
    let params = &lat.params;
    for t in 0..params.count {
        points[t as usize] = vec4(lat.grid_position(lat.slot_vertex(params.base + t)), 0.0);
    }
}

/// `scatter_samples`: samples of slots `base..base+count` into vertex storage; vertices past the lattice
/// edge are marked outside. `vsem` and `vdef` are windows starting at storage index `aux0` (0: the whole
/// arrays).
pub fn scatter_samples(
    lat: &Lattice<'_>,
    samples: &[FieldSample],
    vsdf: &mut [f32],
    vsem: &mut [[f32; 4]],
    vdef: &mut [[f32; 4]],
) {
    let params = &lat.params;
    for t in 0..params.count {
        let s = (params.base + t) as usize;
        let smp = &samples[t as usize];
        let w = s - params.aux0 as usize;
        if lat.in_lattice(lat.slot_vertex(s as u32)) {
            vsdf[s] = smp.sdf;
            vsem[w] = smp.semantics;
            vdef[w] = [
                smp.deformation[0],
                smp.deformation[1],
                smp.deformation[2],
                0.0,
            ];
        } else {
            vsdf[s] = 1.0;
            vsem[w] = [0.0; 4];
            vdef[w] = [0.0; 4];
        }
    }
}
