// Jump flooding (Rong & Tan 2006) on a W x H texel grid: after `init` and `step`s with offsets k (largest
// first, down to 1), every texel holds the index of a near (usually the nearest) seed texel, or NONE.
// `init`: dst[t] = t where src[t] (a texel's triangle id from texture_bake) is not NONE, else NONE.
// `step`: dst[t] = the seed, among src at the 3 x 3 texels t + k * (dx, dy), closest to t (squared integer
// distance; ties go to the smaller seed index, so the result is deterministic). One texel per invocation.

struct Params {
    width: u32,
    height: u32,
    step: u32,
    _p0: u32,
}

@group(0) @binding(0) var<storage, read> src: array<u32>;
@group(0) @binding(1) var<storage, read_write> dst: array<u32>;

var<immediate> params: Params;

const NONE: u32 = 0xffffffffu;

@compute @workgroup_size(64)
fn init(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    if t >= params.width * params.height {
        return;
    }
    if src[t] != NONE {
        dst[t] = t;
    } else {
        dst[t] = NONE;
    }
}

@compute @workgroup_size(64)
fn step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 64u;
    if t >= params.width * params.height {
        return;
    }
    let x = i32(t % params.width);
    let y = i32(t / params.width);
    let k = i32(params.step);
    var best = NONE;
    var best_d = 0;
    for (var dy = -1; dy <= 1; dy++) {
        for (var dx = -1; dx <= 1; dx++) {
            let qx = x + dx * k;
            let qy = y + dy * k;
            if qx < 0 || qy < 0 || qx >= i32(params.width) || qy >= i32(params.height) {
                continue;
            }
            let s = src[u32(qy) * params.width + u32(qx)];
            if s == NONE {
                continue;
            }
            let ex = i32(s % params.width) - x;
            let ey = i32(s / params.width) - y;
            let d = ex * ex + ey * ey;
            if best == NONE || d < best_d || (d == best_d && s < best) {
                best = s;
                best_d = d;
            }
        }
    }
    dst[t] = best;
}
