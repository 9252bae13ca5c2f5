// Fine evaluation on the active bricks: the points of a batch of brick vertices, and the scatter of the
// field's samples into the per-vertex storage (sdf, semantics, deformation as separate arrays, so each
// binding stays within the device's storage-buffer range).
#include "shared/lattice.wgsl"

struct Sample {
    sdf: f32, sem: array<f32, 4>, rgb: array<f32, 3>, def: array<f32, 3>, pad: f32,
}

@group(0) @binding(0) var<storage, read> axes: array<f32>;
@group(0) @binding(1) var<storage, read> bricks: array<u32>;
@group(0) @binding(2) var<storage, read_write> points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> samples: array<Sample>;
@group(0) @binding(4) var<storage, read_write> vsdf: array<f32>;
@group(0) @binding(5) var<storage, read_write> vsem: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> vdef: array<vec4<f32>>;
// Referenced by the shared helpers only; unused by these entry points, so never bound.
@group(0) @binding(7) var<storage, read> brick_slot: array<u32>;

// Points of storage slots base..base+count (vertices past the lattice edge get the clamped position).
@compute @workgroup_size(64)
fn brick_points(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    points[t] = vec4<f32>(grid_position(slot_vertex(params.base + t)), 0.0);
}

// Samples of slots base..base+count into vertex storage; vertices past the lattice edge are marked outside.
// `vsem` and `vdef` are bound as a window starting at storage index `aux0` (the driver binds each batch's
// range, so a lattice larger than one binding still scatters; 0 = the whole array).
@compute @workgroup_size(64)
fn scatter_samples(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    let s = params.base + t;
    let smp = samples[t];
    if in_lattice(slot_vertex(s)) {
        vsdf[s] = smp.sdf;
        vsem[s - params.aux0] = vec4<f32>(smp.sem[0], smp.sem[1], smp.sem[2], smp.sem[3]);
        vdef[s - params.aux0] = vec4<f32>(smp.def[0], smp.def[1], smp.def[2], 0.0);
    } else {
        vsdf[s] = 1.0;
        vsem[s - params.aux0] = vec4<f32>(0.0);
        vdef[s - params.aux0] = vec4<f32>(0.0);
    }
}
