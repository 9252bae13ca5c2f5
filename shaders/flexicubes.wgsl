// FlexiCubes (Shen et al. 2023, inference mode) on the sparse brick lattice, as a chain of passes that
// each write one array, compacted with prefix sums so every output is in a deterministic order:
//   surface_cubes -> (scan) -> compact_cubes -> [field: raw cube weights] -> count_vd -> (scan) ->
//   dual_vertices -> count_quads -> (scan) -> emit_quads -> vertex_normals.
// Cube slots use the vertex storage layout: a cube belongs to the brick of its corner 0.
// The dual-vertex table `dmc` is `DmcTable::packed` (src/extract/dmc_table.rs), two words per configuration:
// word 0 = local dual vertex of edges 0-7 (4 bits each, 0xf: not crossed); word 1 = edges 8-11 in bits 0-15,
// the number of dual vertices in bits 16-19, and the C16/C19 problem face in bits 20-23 as 1 + 2*axis + side
// (0: none). A problem cube whose neighbour across that face is a problem cube too uses the grouping of
// the complementary configuration.
#include "shared/lattice.wgsl"

@group(0) @binding(0) var<storage, read> bricks: array<u32>;
@group(0) @binding(1) var<storage, read> brick_slot: array<u32>;
@group(0) @binding(2) var<storage, read> axes: array<f32>;
@group(0) @binding(3) var<storage, read> lsdf: array<f32>;
// In `dual_vertices`: a window of the deformation starting at storage index `params.aux0`, covering the
// corners of surface cubes base..base+count (the driver splits a lattice larger than one binding this way).
@group(0) @binding(4) var<storage, read> vdef: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> dmc: array<u32>;
@group(0) @binding(6) var<storage, read_write> surf_flags: array<u32>;
@group(0) @binding(7) var<storage, read> surf_scan: array<u32>;
@group(0) @binding(8) var<storage, read_write> surf_cubes: array<u32>;
@group(0) @binding(9) var<storage, read_write> cube_surf: array<u32>;
@group(0) @binding(10) var<storage, read_write> surf_ids: array<u32>;
@group(0) @binding(11) var<storage, read> weights: array<f32>;
@group(0) @binding(12) var<storage, read_write> surf_case: array<u32>;
@group(0) @binding(13) var<storage, read_write> counts: array<u32>;
@group(0) @binding(14) var<storage, read> vd_scan: array<u32>;
@group(0) @binding(15) var<storage, read_write> vd_pos: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read_write> vd_cube: array<u32>;
@group(0) @binding(17) var<storage, read> quad_scan: array<u32>;
@group(0) @binding(18) var<storage, read_write> indices: array<u32>;
@group(0) @binding(19) var<storage, read_write> normals: array<vec4<f32>>;

// FlexiCubes cube_edges: edge e joins corners EDGE_A[e] -> EDGE_B[e]; corner k = (k&1, k>>1&1, k>>2&1).
const EDGE_A = array<u32, 12>(0u, 1u, 4u, 0u, 2u, 3u, 6u, 2u, 2u, 3u, 7u, 6u);
const EDGE_B = array<u32, 12>(1u, 5u, 5u, 4u, 3u, 7u, 7u, 6u, 0u, 1u, 5u, 4u);

fn corner_offset(k: u32) -> vec3<i32> {
    return vec3<i32>(i32(k & 1u), i32((k >> 1u) & 1u), i32((k >> 2u) & 1u));
}

fn res() -> vec3<i32> {
    return vec3<i32>(i32(params.res_x), i32(params.res_y), i32(params.res_z));
}

fn valid_cube(c: vec3<i32>) -> bool {
    return all(c >= vec3<i32>(0)) && all(c < res());
}

// Level sdf at a lattice vertex; vertices that were never evaluated are outside.
fn sdf_at(v: vec3<i32>) -> f32 {
    let s = vertex_slot(v);
    if s == NONE {
        return 1.0;
    }
    return lsdf[s];
}

fn raw_case(c: vec3<i32>) -> u32 {
    var case_id = 0u;
    for (var k = 0u; k < 8u; k++) {
        if sdf_at(c + corner_offset(k)) < 0.0 {
            case_id = case_id | (1u << k);
        }
    }
    return case_id;
}

fn num_vd(case_id: u32) -> u32 {
    return (dmc[case_id * 2u + 1u] >> 16u) & 0xfu;
}

fn edge_vd(case_id: u32, e: u32) -> u32 {
    if e < 8u {
        return (dmc[case_id * 2u] >> (4u * e)) & 0xfu;
    }
    return (dmc[case_id * 2u + 1u] >> (4u * (e - 8u))) & 0xfu;
}

fn problem_face(case_id: u32) -> u32 {
    return (dmc[case_id * 2u + 1u] >> 20u) & 0xfu;
}

// The configuration after the C16/C19 check against the neighbour across the problem face.
fn final_case(c: vec3<i32>, case_id: u32) -> u32 {
    let pf = problem_face(case_id);
    if pf == 0u {
        return case_id;
    }
    let axis = (pf - 1u) / 2u;
    var d = vec3<i32>(0);
    d[axis] = select(-1, 1, ((pf - 1u) & 1u) == 1u);
    let n = c + d;
    if !valid_cube(n) || problem_face(raw_case(n)) == 0u {
        return case_id;
    }
    return 255u - case_id;
}

fn cube_slot(c: vec3<i32>) -> u32 {
    if !valid_cube(c) {
        return NONE;
    }
    return vertex_slot(c);
}

@compute @workgroup_size(64)
fn surface_cubes(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    let c = slot_vertex(t);
    var flag = 0u;
    if valid_cube(c) {
        let case_id = raw_case(c);
        flag = select(0u, 1u, case_id != 0u && case_id != 255u);
    }
    surf_flags[t] = flag;
}

@compute @workgroup_size(64)
fn compact_cubes(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    if surf_flags[t] != 0u {
        let k = surf_scan[t];
        let c = vec3<u32>(slot_vertex(t));
        surf_cubes[k] = t;
        cube_surf[t] = k;
        surf_ids[k] = (c.x * params.res_y + c.y) * params.res_z + c.z;
    } else {
        cube_surf[t] = NONE;
    }
}

@compute @workgroup_size(64)
fn count_vd(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = thread_index(gid, nwg, 64u);
    if k >= params.count {
        return;
    }
    let c = slot_vertex(surf_cubes[k]);
    let fc = final_case(c, raw_case(c));
    surf_case[k] = fc;
    counts[k] = num_vd(fc);
}

fn tanh_w(x: f32) -> f32 {
    return tanh(x) * 0.5 + 1.0;
}

@compute @workgroup_size(64)
fn dual_vertices(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg, 64u);
    if t >= params.count {
        return;
    }
    let k = params.base + t;
    let c = slot_vertex(surf_cubes[k]);
    let fc = surf_case[k];
    let base = vd_scan[k];
    let wb = k * 21u;
    let gamma = 1.0 / (1.0 + exp(-weights[wb + 20u])) * 0.5 + 0.25;
    var x: array<vec3<f32>, 8>;
    var s: array<f32, 8>;
    var alpha: array<f32, 8>;
    for (var j = 0u; j < 8u; j++) {
        let v = c + corner_offset(j);
        let slot = vertex_slot(v);
        var d = vec3<f32>(0.0);
        var sd = 1.0;
        if slot != NONE {
            d = vdef[slot - params.aux0].xyz;
            sd = lsdf[slot];
        }
        x[j] = grid_position(v) + d;
        s[j] = sd;
        alpha[j] = tanh_w(weights[wb + 12u + j]);
    }
    let n = num_vd(fc);
    for (var i = 0u; i < n; i++) {
        var acc = vec3<f32>(0.0);
        var bsum = 0.0;
        for (var e = 0u; e < 12u; e++) {
            if edge_vd(fc, e) != i {
                continue;
            }
            let a = EDGE_A[e];
            let b = EDGE_B[e];
            let wa = s[a] * alpha[a];
            let wbb = s[b] * alpha[b];
            let ue = (x[a] * wbb - x[b] * wa) / (wbb - wa);
            let beta = tanh_w(weights[wb + e]);
            acc = acc + ue * beta;
            bsum = bsum + beta;
        }
        vd_pos[base + i] = vec4<f32>(acc / bsum, gamma);
        vd_cube[base + i] = k;
    }
}

fn sign_change(v0: vec3<i32>, v1: vec3<i32>) -> bool {
    return (sdf_at(v0) < 0.0) != (sdf_at(v1) < 0.0);
}

// Whether the cube at o owns a quad on its axis-`axis` edge from corner 0 (0 = x, 1 = y, 2 = z): the edge
// changes sign and all four cubes around it exist.
fn owns_quad(o: vec3<i32>, axis: u32) -> bool {
    if !valid_cube(o) {
        return false;
    }
    var step = vec3<i32>(0);
    step[axis] = 1;
    if !sign_change(o, o + step) {
        return false;
    }
    var need = vec3<i32>(1);
    need[axis] = 0;
    return all(o >= need);
}

fn vd_of(c: vec3<i32>, e: u32) -> u32 {
    let k = cube_surf[cube_slot(c)];
    return vd_scan[k] + edge_vd(surf_case[k], e);
}

// The two triangles of the quad owned by cube o on `axis`: the four cubes around the edge in ascending cube
// index with their local edge numbers, reordered so faces point to positive sdf, split along the diagonal
// with the larger gamma product.
fn build_quad(o: vec3<i32>, axis: u32) -> array<u32, 6> {
    var q: array<u32, 4>;
    var first: vec3<i32>;
    if axis == 0u {
        q = array<u32, 4>(vd_of(o - vec3<i32>(0, 1, 1), 6u), vd_of(o - vec3<i32>(0, 1, 0), 4u),
                          vd_of(o - vec3<i32>(0, 0, 1), 2u), vd_of(o, 0u));
        first = o;
    } else if axis == 1u {
        q = array<u32, 4>(vd_of(o - vec3<i32>(1, 0, 1), 10u), vd_of(o - vec3<i32>(1, 0, 0), 9u),
                          vd_of(o - vec3<i32>(0, 0, 1), 11u), vd_of(o, 8u));
        // y-edges are listed (y+1, y) in cube_edges: the first endpoint is the upper one.
        first = o + vec3<i32>(0, 1, 0);
    } else {
        q = array<u32, 4>(vd_of(o - vec3<i32>(1, 1, 0), 5u), vd_of(o - vec3<i32>(1, 0, 0), 1u),
                          vd_of(o - vec3<i32>(0, 1, 0), 7u), vd_of(o, 3u));
        first = o;
    }
    var r: array<u32, 4>;
    if sdf_at(first) > 0.0 {
        r = array<u32, 4>(q[0], q[1], q[3], q[2]);
    } else {
        r = array<u32, 4>(q[2], q[3], q[1], q[0]);
    }
    let g02 = vd_pos[r[0]].w * vd_pos[r[2]].w;
    let g13 = vd_pos[r[1]].w * vd_pos[r[3]].w;
    if g02 > g13 {
        return array<u32, 6>(r[0], r[1], r[2], r[0], r[2], r[3]);
    }
    return array<u32, 6>(r[0], r[1], r[3], r[3], r[1], r[2]);
}

@compute @workgroup_size(64)
fn count_quads(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = thread_index(gid, nwg, 64u);
    if k >= params.count {
        return;
    }
    let c = slot_vertex(surf_cubes[k]);
    var n = 0u;
    for (var axis = 0u; axis < 3u; axis++) {
        if owns_quad(c, axis) {
            n++;
        }
    }
    counts[k] = n;
}

@compute @workgroup_size(64)
fn emit_quads(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = thread_index(gid, nwg, 64u);
    if k >= params.count {
        return;
    }
    let c = slot_vertex(surf_cubes[k]);
    var at = quad_scan[k] * 6u;
    for (var axis = 0u; axis < 3u; axis++) {
        if owns_quad(c, axis) {
            let t = build_quad(c, axis);
            for (var i = 0u; i < 6u; i++) {
                indices[at + i] = t[i];
            }
            at += 6u;
        }
    }
}

// Owner cube offset and axis of local edge e: the quad of lattice edge e belongs to the cube whose corner 0
// is the edge's lower endpoint.
fn edge_owner(e: u32) -> vec4<i32> {
    switch e {
        case 0u: { return vec4<i32>(0, 0, 0, 0); }
        case 2u: { return vec4<i32>(0, 0, 1, 0); }
        case 4u: { return vec4<i32>(0, 1, 0, 0); }
        case 6u: { return vec4<i32>(0, 1, 1, 0); }
        case 8u: { return vec4<i32>(0, 0, 0, 1); }
        case 9u: { return vec4<i32>(1, 0, 0, 1); }
        case 10u: { return vec4<i32>(1, 0, 1, 1); }
        case 11u: { return vec4<i32>(0, 0, 1, 1); }
        case 3u: { return vec4<i32>(0, 0, 0, 2); }
        case 1u: { return vec4<i32>(1, 0, 0, 2); }
        case 5u: { return vec4<i32>(1, 1, 0, 2); }
        default: { return vec4<i32>(0, 1, 0, 2); }
    }
}

// Area-weighted normals gathered per vertex (no float atomics, so results are bit-reproducible).
@compute @workgroup_size(64)
fn vertex_normals(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = thread_index(gid, nwg, 64u);
    if j >= params.count {
        return;
    }
    let k = vd_cube[j];
    let local = j - vd_scan[k];
    let c = slot_vertex(surf_cubes[k]);
    let fc = surf_case[k];
    var n = vec3<f32>(0.0);
    for (var e = 0u; e < 12u; e++) {
        if edge_vd(fc, e) != local {
            continue;
        }
        let ow = edge_owner(e);
        let o = c + ow.xyz;
        let axis = u32(ow.w);
        if !owns_quad(o, axis) {
            continue;
        }
        let t = build_quad(o, axis);
        for (var f = 0u; f < 2u; f++) {
            let i0 = t[f * 3u];
            let i1 = t[f * 3u + 1u];
            let i2 = t[f * 3u + 2u];
            if i0 == j || i1 == j || i2 == j {
                let p0 = vd_pos[i0].xyz;
                n = n + cross(vd_pos[i1].xyz - p0, vd_pos[i2].xyz - p0);
            }
        }
    }
    let len = length(n);
    normals[j] = vec4<f32>(select(vec3<f32>(0.0), n / len, len > 0.0), 0.0);
}
