// view_depth: rasterises triangles (model frame) into a pinhole view's depth buffer, the visibility of the
// texture bake's back-projection (host: src/kernels/view_depth.rs; CPU reference:
// src/kernels/cpu/view_depth.rs, the same steps in the same order).
//
// Invocation `index` (2-D dispatch: gid.x + gid.y * nwg.x * 64) rasterises triangle `params.base + index`
// when `index < params.count`. Its corners go to camera coordinates (x = dot(p - pos, right), y = dot(p - pos,
// down), z = dot(p - pos, forward)); a triangle with a corner at z <= `near` is skipped (no clipping), so is a
// degenerate one (zero or non-finite screen area). Screen position: (cx + fx * x / z, cy + fy * y / z).
// Every pixel centre (i + 0.5, j + 0.5) inside or on an edge of the triangle (all three edge functions >= 0
// after orienting the triangle positively; both windings are drawn, nothing is culled) gets the
// perspective-correct camera z (1 / sum(l_k / z_k), l_k the screen barycentrics) times the length of the
// pixel's ray vector (forward + a * right + b * down, a = (i + 0.5 - cx) / fx, b = (j + 0.5 - cy) / fy):
// the distance from the camera centre along the ray, the depth of field/render.rs's pinhole camera. Each
// vertex's w holds its mesh's tag (0..7; the tag of a triangle is its first corner's): the value written is
// the depth's f32 bits with the low 3 bits replaced by the tag, and the buffer keeps the smallest
// (atomicMin: positive floats order like their u32 bits), so it holds the nearest depth (to 8 ulp) and which
// mesh it belongs to, whatever order the triangles run in; within 8 ulp the smaller tag wins. The host fills
// the buffer with +inf bits (tag 0) first.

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
    height: u32,
    base: u32,
    count: u32,
    near: f32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<storage, read> verts: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> indices: array<u32>;
@group(0) @binding(2) var<storage, read_write> depth: array<atomic<u32>>;

var<immediate> params: Params;

fn edge(a: vec2<f32>, b: vec2<f32>, p: vec2<f32>) -> f32 {
    return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let index = gid.x + gid.y * (nwg.x * 64u);
    if (index >= params.count) {
        return;
    }
    let t = params.base + index;
    let o = vec3<f32>(params.pos_x, params.pos_y, params.pos_z);
    let right = vec3<f32>(params.right_x, params.right_y, params.right_z);
    let down = vec3<f32>(params.down_x, params.down_y, params.down_z);
    let fwd = vec3<f32>(params.fwd_x, params.fwd_y, params.fwd_z);
    var s: array<vec2<f32>, 3>;
    var z: array<f32, 3>;
    for (var c = 0u; c < 3u; c++) {
        let d = verts[indices[t * 3u + c]].xyz - o;
        let zc = dot(d, fwd);
        if (!(zc > params.near)) {
            return;
        }
        z[c] = zc;
        s[c] = vec2<f32>(params.cx + params.fx * (dot(d, right) / zc), params.cy + params.fy * (dot(d, down) / zc));
    }
    let tag = u32(clamp(verts[indices[t * 3u]].w, 0.0, 7.0));
    let area = edge(s[0], s[1], s[2]);
    if (!(abs(area) > 0.0 && abs(area) <= 3.0e38)) {
        return;
    }
    let sign = select(1.0, -1.0, area < 0.0);
    let w = f32(params.width);
    let h = f32(params.height);
    let lo = min(min(s[0], s[1]), s[2]);
    let hi = max(max(s[0], s[1]), s[2]);
    let x0 = u32(clamp(ceil(lo.x - 0.5), 0.0, w));
    let x1 = u32(clamp(floor(hi.x - 0.5) + 1.0, 0.0, w));
    let y0 = u32(clamp(ceil(lo.y - 0.5), 0.0, h));
    let y1 = u32(clamp(floor(hi.y - 0.5) + 1.0, 0.0, h));
    for (var j = y0; j < y1; j++) {
        for (var i = x0; i < x1; i++) {
            let p = vec2<f32>(f32(i) + 0.5, f32(j) + 0.5);
            let l0 = sign * edge(s[1], s[2], p);
            let l1 = sign * edge(s[2], s[0], p);
            let l2 = sign * edge(s[0], s[1], p);
            if (l0 >= 0.0 && l1 >= 0.0 && l2 >= 0.0) {
                let aa = abs(area);
                let inv = (l0 / aa) / z[0] + (l1 / aa) / z[1] + (l2 / aa) / z[2];
                let a = (p.x - params.cx) / params.fx;
                let b = (p.y - params.cy) / params.fy;
                let dd = (1.0 / inv) * sqrt(1.0 + a * a + b * b);
                atomicMin(&depth[j * params.width + i], (bitcast<u32>(dd) & ~7u) | tag);
            }
        }
    }
}
