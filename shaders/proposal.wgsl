// Coarse-to-fine proposal (StdGEN++ eq. 4-5): coarse samples at the even fine vertices, an inside flag per
// coarse vertex, a 3x3x3 dilation fused with the nearest upsampling to 8^3 bricks, and the compaction of the
// active bricks into a list and a slot table (prefix sum, so the order is deterministic).
#include "shared/lattice.wgsl"

struct Sample {
    sdf: f32, sem: array<f32, 4>, rgb: array<f32, 3>, def: array<f32, 3>, pad: f32,
}

@group(0) @binding(0) var<storage, read> axes: array<f32>;
@group(0) @binding(1) var<storage, read_write> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> samples: array<Sample>;
@group(0) @binding(3) var<storage, read_write> coarse_flags: array<u32>;
@group(0) @binding(4) var<storage, read_write> brick_flags: array<u32>;
@group(0) @binding(5) var<storage, read> brick_scan: array<u32>;
@group(0) @binding(6) var<storage, read_write> bricks: array<u32>;
@group(0) @binding(7) var<storage, read_write> brick_slot: array<u32>;

fn coarse_to_fine(c: u32, res: u32) -> u32 {
    return min(2u * c, res);
}

// Points of coarse vertices base..base+count (coarse vertex c sits on fine vertex min(2c, res)).
@compute @workgroup_size(64)
fn coarse_points(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    let c = params.base + t;
    let cz = c % params.cres_z;
    let r = c / params.cres_z;
    let v = vec3<u32>(coarse_to_fine(r / params.cres_y, params.res_x), coarse_to_fine(r % params.cres_y, params.res_y),
                      coarse_to_fine(cz, params.res_z));
    points[t] = vec4<f32>(grid_position(vec3<i32>(v)), 0.0);
}

// Inside flag of coarse vertices base..base+count: sdf below the margin.
@compute @workgroup_size(64)
fn coarse_inside(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    coarse_flags[params.base + t] = select(0u, 1u, samples[t].sdf < params.margin);
}

// A brick is active when one of its fine vertices has, at its nearest coarse vertex (both for ties), a
// 3x3x3 coarse neighbourhood with an inside sample. Brick b spans fine vertices 8b..8b+7, i.e. coarse
// vertices 4b..4b+4, dilated to 4b-1..4b+5.
@compute @workgroup_size(64)
fn mark_bricks(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    let bz = t % params.nb_z;
    let r = t / params.nb_z;
    let b = vec3<i32>(i32(r / params.nb_y), i32(r % params.nb_y), i32(bz));
    let hi = vec3<i32>(i32(params.cres_x) - 1, i32(params.cres_y) - 1, i32(params.cres_z) - 1);
    let lo = clamp(b * 4 - vec3<i32>(1), vec3<i32>(0), hi);
    let up = clamp(b * 4 + vec3<i32>(5), vec3<i32>(0), hi);
    var hit = 0u;
    for (var x = lo.x; x <= up.x; x++) {
        for (var y = lo.y; y <= up.y; y++) {
            for (var z = lo.z; z <= up.z; z++) {
                let c = (u32(x) * params.cres_y + u32(y)) * params.cres_z + u32(z);
                hit = hit | coarse_flags[c];
            }
        }
    }
    brick_flags[t] = hit;
}

// Active bricks to a list (in brick order) and the brick -> slot table.
@compute @workgroup_size(64)
fn compact_bricks(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    if brick_flags[t] != 0u {
        let s = brick_scan[t];
        bricks[s] = t;
        brick_slot[t] = s;
    } else {
        brick_slot[t] = NONE;
    }
}
