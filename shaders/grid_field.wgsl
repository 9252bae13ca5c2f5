// The replay field: precomputed samples on a lattice (e.g. a reference run's grid stage), looked up at the
// nearest lattice vertex of each point, and precomputed raw FlexiCubes weights looked up by cube index.

struct Sample {
    sdf: f32, sem: array<f32, 4>, rgb: array<f32, 3>, def: array<f32, 3>, pad: f32,
}

struct Params {
    count: u32, res_x: u32, res_y: u32, res_z: u32,
    scale_x: f32, scale_y: f32, scale_z: f32, _p0: u32,
}

@group(0) @binding(0) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> samples: array<Sample>;
@group(0) @binding(2) var<storage, read> table: array<Sample>;
@group(0) @binding(3) var<storage, read> cubes: array<u32>;
@group(0) @binding(4) var<storage, read_write> weights: array<f32>;
@group(0) @binding(5) var<storage, read> table_weights: array<f32>;

var<immediate> params: Params;

fn thread_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

fn nearest(p: f32, res: u32, scale: f32) -> u32 {
    return u32(clamp(round((p / scale + 0.5) * f32(res)), 0.0, f32(res)));
}

@compute @workgroup_size(64)
fn eval_points(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= params.count {
        return;
    }
    let p = points[t].xyz;
    let i = vec3<u32>(nearest(p.x, params.res_x, params.scale_x), nearest(p.y, params.res_y, params.scale_y),
                      nearest(p.z, params.res_z, params.scale_z));
    samples[t] = table[(i.x * (params.res_y + 1u) + i.y) * (params.res_z + 1u) + i.z];
}

@compute @workgroup_size(64)
fn cube_weights(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= params.count {
        return;
    }
    let c = cubes[t];
    // Ids past the replay grid get zeros (plain dual-marching-cubes weights) instead of an out-of-range read.
    if c >= params.res_x * params.res_y * params.res_z {
        for (var i = 0u; i < 21u; i++) {
            weights[t * 21u + i] = 0.0;
        }
        return;
    }
    for (var i = 0u; i < 21u; i++) {
        weights[t * 21u + i] = table_weights[c * 21u + i];
    }
}
