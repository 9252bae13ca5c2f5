// Point sets the triplane decoder samples, as [m, 3] floats for triplane_sample.
// `pack`: points vec4 (xyz used) at index base + i -> out[i].
// `cube_corners`: the 8 undeformed corner vertices of cube cubes[base + i] of the grid (cube id
// (cx*res_y + cy)*res_z + cz; corner k = (k&1, k>>1&1, k>>2&1)) -> out[8i + k], positions read from the
// host's axis table (bit-exact with the reference grid). Ids past the grid give points outside every
// plane (zero features). One point per invocation.

struct Params {
    count: u32,
    base: u32,
    res_x: u32,
    res_y: u32,
    res_z: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> cubes: array<u32>;
@group(0) @binding(2) var<storage, read> axes: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

// Outside [-1, 1] by more than a texel of any plane resolution: every bilinear tap is off the plane.
const OUTSIDE: f32 = 4.0;

@compute @workgroup_size(256)
fn pack(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i >= params.count {
        return;
    }
    let p = points[params.base + i];
    out[i * 3u] = p.x;
    out[i * 3u + 1u] = p.y;
    out[i * 3u + 2u] = p.z;
}

@compute @workgroup_size(256)
fn cube_corners(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * 256u;
    if idx >= params.count * 8u {
        return;
    }
    let c = cubes[params.base + idx / 8u];
    let k = idx % 8u;
    let n_cubes = params.res_x * params.res_y * params.res_z;
    var p = vec3<f32>(OUTSIDE);
    if c < n_cubes {
        let cz = c % params.res_z;
        let t = c / params.res_z;
        let cy = t % params.res_y;
        let cx = t / params.res_y;
        let vx = cx + (k & 1u);
        let vy = cy + ((k >> 1u) & 1u);
        let vz = cz + ((k >> 2u) & 1u);
        p = vec3<f32>(axes[vx], axes[params.res_x + 1u + vy], axes[params.res_x + params.res_y + 2u + vz]);
    }
    out[idx * 3u] = p.x;
    out[idx * 3u + 1u] = p.y;
    out[idx * 3u + 2u] = p.z;
}
