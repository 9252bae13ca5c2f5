// Per-layer SDF on the sparse lattice, exactly as the reference's get_sdf_deformation_prediction:
// f_P = max(f, max_{s not in P} p_s - max_{s in P} p_s); levels 3 (cloth) and 4 (hair) restore the raw sdf on
// vertices whose 6-neighbour cross contains a vertex with argmax == the layer's class; then the empty-shape
// test counts interior signs and tracks min/max for the fix (applied by `empty_fix` on dense lattices).
#include "shared/lattice.wgsl"

@group(0) @binding(0) var<storage, read> bricks: array<u32>;
@group(0) @binding(1) var<storage, read> brick_slot: array<u32>;
@group(0) @binding(2) var<storage, read> vsdf: array<f32>;
// A window of the semantics starting at storage index `params.aux0` (in `layer_sdf`): it must cover the slots
// dispatched and their 6-neighbours (the driver splits a lattice larger than one binding this way).
@group(0) @binding(3) var<storage, read> vsem: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> lsdf: array<f32>;
@group(0) @binding(5) var<storage, read_write> counters: array<atomic<u32>>;
// Unused by these kernels (positions are not needed); declared for the shared helpers.
@group(0) @binding(6) var<storage, read> axes: array<f32>;

// Whether class s is kept by level L (0 hair, 1/2 skin, 3 cloth).
fn keeps(level: u32, s: u32) -> bool {
    switch level {
        case 0u: { return true; }
        case 1u: { return s != 0u; }
        case 2u: { return s == 1u || s == 2u; }
        case 3u: { return s == 3u; }
        default: { return s == 0u; }
    }
}

// torch.argmax: the first maximum.
fn argmax4(p: vec4<f32>) -> u32 {
    var best = 0u;
    var v = p.x;
    if p.y > v { best = 1u; v = p.y; }
    if p.z > v { best = 2u; v = p.z; }
    if p.w > v { best = 3u; }
    return best;
}

fn is_class(v: vec3<i32>, cls: u32) -> bool {
    let s = vertex_slot(v);
    if s == NONE {
        return false;
    }
    return argmax4(vsem[s - params.aux0]) == cls;
}

fn order_key(f: f32) -> u32 {
    let b = bitcast<u32>(f);
    if (b & 0x80000000u) != 0u {
        return ~b;
    }
    return b | 0x80000000u;
}

fn is_interior(v: vec3<i32>) -> bool {
    return all(v >= vec3<i32>(1)) && v.x < i32(params.res_x) && v.y < i32(params.res_y) && v.z < i32(params.res_z);
}

// The level sdf of slot s (1.0 off the lattice).
fn level_value(s: u32) -> f32 {
    let v = slot_vertex(s);
    if !in_lattice(v) {
        return 1.0;
    }
    let f = vsdf[s];
    let p = vsem[s - params.aux0];
    var l = f;
    let level = params.level;
    if level != 0u {
        var keep = -1e30;
        var drop = -1e30;
        for (var c = 0u; c < 4u; c++) {
            if keeps(level, c) {
                keep = max(keep, p[c]);
            } else {
                drop = max(drop, p[c]);
            }
        }
        l = max(f, drop - keep);
        if level == 3u || level == 4u {
            let cls = select(0u, 3u, level == 3u);
            let hit = is_class(v, cls) || is_class(v + vec3<i32>(1, 0, 0), cls) || is_class(v - vec3<i32>(1, 0, 0), cls)
                || is_class(v + vec3<i32>(0, 1, 0), cls) || is_class(v - vec3<i32>(0, 1, 0), cls)
                || is_class(v + vec3<i32>(0, 0, 1), cls) || is_class(v - vec3<i32>(0, 0, 1), cls);
            if hit {
                l = f;
            }
        }
    }
    return l;
}

@compute @workgroup_size(64)
fn layer_sdf(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(subgroup_invocation_id) lane: u32) {
    let t = thread_index(gid, nwg, 64u);
    var pos = 0u;
    var neg = 0u;
    var kmin = 0xffffffffu;
    var kmax = 0u;
    if t < params.count {
        let s = params.base + t;
        let v = slot_vertex(s);
        let l = level_value(s);
        lsdf[s] = l;
        if in_lattice(v) {
            if is_interior(v) {
                pos = select(0u, 1u, l > 0.0);
                neg = select(0u, 1u, l < 0.0);
            }
            kmin = order_key(l);
            kmax = kmin;
        }
    }
    // One atomic per subgroup instead of one per vertex: the four counters are shared by every thread.
    let sp = subgroupAdd(pos);
    let sn = subgroupAdd(neg);
    let smin = subgroupMin(kmin);
    let smax = subgroupMax(kmax);
    if lane == 0u {
        atomicAdd(&counters[0], sp);
        atomicAdd(&counters[1], sn);
        atomicMin(&counters[2], smin);
        atomicMax(&counters[3], smax);
    }
}

// The reference's empty-shape fix: centre vertex (res/2+1 per axis) <- aux0 (= 1 - min), the two-vertex-thick
// boundary shell <- aux1 (= -1 - max), both as f32 bits, an exact 0 leaving the old value. Only meaningful on
// dense lattices.
@compute @workgroup_size(64)
fn empty_fix(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    let s = params.base + t;
    let v = slot_vertex(s);
    if !in_lattice(v) {
        return;
    }
    let res = vec3<i32>(i32(params.res_x), i32(params.res_y), i32(params.res_z));
    let centre = bitcast<f32>(params.aux0);
    let shell = bitcast<f32>(params.aux1);
    // The reference writes the centre, then the shell (which wins where the centre lies in it, i.e. an axis
    // of at most 4 cubes), each through a `new == 0` mask: an update that is exactly 0 is not written.
    if (any(v < vec3<i32>(2)) || any(v > res - vec3<i32>(2))) && shell != 0.0 {
        lsdf[s] = shell;
    } else if all(v == res / 2 + vec3<i32>(1)) && centre != 0.0 {
        lsdf[s] = centre;
    }
}
