// Shared by the extraction kernels: the sparse brick lattice and its parameter block.
// A fine grid of (res+1)^3 vertices is stored in bricks of 8x8x8 vertices; `brick_slot` maps a brick
// (x-major like the grid) to its storage slot or NONE. Vertex storage index = slot*512 + (lx*8+ly)*8+lz.
// The including file declares `brick_slot: array<u32>` and `axes: array<f32>` (x coords, then y, then z).

struct Params {
    res_x: u32, res_y: u32, res_z: u32, count: u32,
    nb_x: u32, nb_y: u32, nb_z: u32, base: u32,
    cres_x: u32, cres_y: u32, cres_z: u32, level: u32,
    margin: f32, dense: u32, aux0: u32, aux1: u32,
}

var<immediate> params: Params;

const NONE: u32 = 0xffffffffu;
const BRICK_VERTS: u32 = 512u;

fn thread_index(gid: vec3<u32>, nwg: vec3<u32>, wg_x: u32) -> u32 {
    return gid.x + gid.y * nwg.x * wg_x;
}

fn in_lattice(v: vec3<i32>) -> bool {
    return all(v >= vec3<i32>(0)) && v.x <= i32(params.res_x) && v.y <= i32(params.res_y) && v.z <= i32(params.res_z);
}

// Storage index of lattice vertex v, or NONE when its brick is not active (or v is off the lattice).
fn vertex_slot(v: vec3<i32>) -> u32 {
    if !in_lattice(v) {
        return NONE;
    }
    let u = vec3<u32>(v);
    let b = u >> vec3<u32>(3u);
    let slot = brick_slot[(b.x * params.nb_y + b.y) * params.nb_z + b.z];
    if slot == NONE {
        return NONE;
    }
    let l = u & vec3<u32>(7u);
    return slot * BRICK_VERTS + (l.x * 8u + l.y) * 8u + l.z;
}

// Lattice coordinate of storage index `s` given the brick list.
fn slot_vertex(s: u32) -> vec3<i32> {
    let b = bricks[s / BRICK_VERTS];
    let bz = b % params.nb_z;
    let t = b / params.nb_z;
    let bv = vec3<u32>(t / params.nb_y, t % params.nb_y, bz);
    let l = s % BRICK_VERTS;
    return vec3<i32>(bv * 8u + vec3<u32>(l / 64u, (l / 8u) % 8u, l % 8u));
}

// Undeformed position of lattice vertex v (coordinates precomputed on the host, bit-exact with the reference).
fn grid_position(v: vec3<i32>) -> vec3<f32> {
    let u = vec3<u32>(clamp(v, vec3<i32>(0), vec3<i32>(i32(params.res_x), i32(params.res_y), i32(params.res_z))));
    return vec3<f32>(axes[u.x], axes[params.res_x + 1u + u.y], axes[params.res_x + params.res_y + 2u + u.z]);
}
