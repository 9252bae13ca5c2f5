// view_render: the analytic reference character (shared/reference_character.wgsl) seen through a pinhole
// camera, by sphere tracing; the GPU side of src/field/render.rs for that field (CPU reference:
// src/kernels/cpu/view_render.rs, the same steps in the same order).
//
// Invocation `index` (2-D dispatch: gid.x + gid.y * nwg.x * 64) renders pixel `params.base + index` (row-major,
// row 0 at the top) when that is below `params.count`. Its ray leaves `position` along the unit vector through
// forward + ((x - cx) / fx) * right + ((y - cy) / fy) * down at the pixel centre (x, y) = (i + 0.5, j + 0.5);
// at most `max_steps` steps t += sdf(ray(t)), a hit where sdf < hit_eps, a miss past `max_depth` or on a
// non-finite sdf. A hit is shaded at t + hit_eps (just inside, where the surface's part wins).
// Output per pixel (one vec4<u32>): x = RGBA8 (r | g << 8 | b << 16 | a << 24; sRGB of the linear colour, alpha
// 255; white with alpha 0 on a miss), y = class (argmax of the semantics, lowest index on ties; 255 on a
// miss), z = bitcast depth (the ray distance of the shading point; +inf on a miss), w = steps taken.

struct Params {
    pos_x: f32,
    pos_y: f32,
    pos_z: f32,
    right_x: f32,
    right_y: f32,
    right_z: f32,
    down_x: f32,
    down_y: f32,
    down_z: f32,
    fwd_x: f32,
    fwd_y: f32,
    fwd_z: f32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    count: u32,
    base: u32,
    max_steps: u32,
    hit_eps: f32,
    max_depth: f32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read_write> pixels: array<vec4<u32>>;
var<immediate> params: Params;

#include "shared/reference_character.wgsl"

fn to_srgb8(v: f32) -> u32 {
    let c = clamp(v, 0.0, 1.0);
    var s: f32;
    if (c <= 0.0031308) {
        s = 12.92 * c;
    } else {
        s = 1.055 * pow(c, 1.0 / 2.4) - 0.055;
    }
    return u32(clamp(s, 0.0, 1.0) * 255.0 + 0.5);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let index = gid.x + gid.y * (nwg.x * 64u);
    if (index >= params.count) {
        return;
    }
    let pix = params.base + index;
    let x = f32(pix % params.width) + 0.5;
    let y = f32(pix / params.width) + 0.5;
    let o = vec3<f32>(params.pos_x, params.pos_y, params.pos_z);
    let right = vec3<f32>(params.right_x, params.right_y, params.right_z);
    let down = vec3<f32>(params.down_x, params.down_y, params.down_z);
    let fwd = vec3<f32>(params.fwd_x, params.fwd_y, params.fwd_z);
    let a = (x - params.cx) / params.fx;
    let b = (y - params.cy) / params.fy;
    let d0 = fwd + a * right + b * down;
    let dir = d0 / sqrt(dot(d0, d0));

    var t = 0.0;
    var hit = false;
    var steps = 0u;
    for (var s = 0u; s < params.max_steps; s++) {
        steps = s + 1u;
        let d = field_sdf(o + t * dir);
        if (!(abs(d) <= 3.0e38)) {
            break;
        }
        if (d < params.hit_eps) {
            hit = true;
            break;
        }
        t += d;
        if (!(t <= params.max_depth)) {
            break;
        }
    }
    var out = vec4<u32>(0x00ffffffu, 255u, 0x7f800000u, steps);
    if (hit) {
        let depth = t + params.hit_eps;
        let smp = eval_sample(o + depth * dir);
        var best = 0u;
        for (var c = 1u; c < 4u; c++) {
            if (smp.sem[c] > smp.sem[best]) {
                best = c;
            }
        }
        let rgba = to_srgb8(smp.rgb[0]) | (to_srgb8(smp.rgb[1]) << 8u) | (to_srgb8(smp.rgb[2]) << 16u)
            | (255u << 24u);
        out = vec4<u32>(rgba, best, bitcast<u32>(depth), steps);
    }
    pixels[pix] = out;
}
