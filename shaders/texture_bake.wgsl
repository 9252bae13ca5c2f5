// Rasterises a mesh's triangles in UV space into a W x H texel grid and resolves each texel's surface point.
// Texel (i, j) has its centre at uv ((i + 0.5) / W, (j + 0.5) / H) (row j from the image's top, glTF's v).
//
// `cover`: one invocation per triangle; for every texel centre the triangle covers (top-left rule, so a
// centre on an edge shared by two triangles belongs to exactly one), atomicMin(ids[texel], triangle).
// Edge functions are evaluated with the edge's endpoints in a canonical (lexicographic) order, so the two
// triangles sharing an edge compute bit-identical values of opposite sign and the tie rule is exact.
// `resolve`: one invocation per texel of the band [base, base + count): a covered texel gets its triangle,
// barycentrics, the interpolated point and unit normal (kind 1); an uncovered texel whose nearest covered
// texel (`seeds`, from jump_flood) is within `gutter` texels gets that texel's triangle with the barycentrics
// of its own centre clamped to the triangle (kind 2); anything else is empty (kind 0, triangle NONE).
// Vertices are 3 vec4 each: position, normal, uv (xy). Output: 3 vec4 per texel: (point, bitcast tri),
// (normal, kind), (b0, b1, b2, 0).

struct Params {
    width: u32,
    height: u32,
    base: u32,
    count: u32,
    gutter: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<storage, read> verts: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> indices: array<u32>;
@group(0) @binding(2) var<storage, read_write> ids: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read> seeds: array<u32>;
@group(0) @binding(4) var<storage, read_write> out: array<vec4<f32>>;

var<immediate> params: Params;

const NONE: u32 = 0xffffffffu;

// The edge function of (a, b) at p, computed from the endpoints in lexicographic order and signed for a -> b.
fn edge(a: vec2<f32>, b: vec2<f32>, p: vec2<f32>) -> f32 {
    var q0 = a;
    var q1 = b;
    var s = 1.0;
    if b.x < a.x || (b.x == a.x && b.y < a.y) {
        q0 = b;
        q1 = a;
        s = -1.0;
    }
    return s * ((q1.x - q0.x) * (p.y - q0.y) - (q1.y - q0.y) * (p.x - q0.x));
}

// Whether a centre exactly on edge a -> b (of a positively oriented triangle) belongs to the triangle.
// The reversed edge gets the opposite answer, so a shared edge has exactly one owner.
fn owned(a: vec2<f32>, b: vec2<f32>) -> bool {
    let d = b - a;
    return d.y > 0.0 || (d.y == 0.0 && d.x < 0.0);
}

fn inside(w: f32, a: vec2<f32>, b: vec2<f32>) -> bool {
    return w > 0.0 || (w == 0.0 && owned(a, b));
}

fn uv_texels(v: u32) -> vec2<f32> {
    return verts[v * 3u + 2u].xy * vec2<f32>(f32(params.width), f32(params.height));
}

struct Tri {
    v: vec3<u32>,
    // Texel-space corners, positively oriented (c1 and c2 swapped when the UV winding is negative).
    c0: vec2<f32>,
    c1: vec2<f32>,
    c2: vec2<f32>,
    flipped: bool,
    area: f32,
}

fn load_tri(t: u32) -> Tri {
    var r: Tri;
    r.v = vec3<u32>(indices[t * 3u], indices[t * 3u + 1u], indices[t * 3u + 2u]);
    r.c0 = uv_texels(r.v.x);
    r.c1 = uv_texels(r.v.y);
    r.c2 = uv_texels(r.v.z);
    r.area = edge(r.c0, r.c1, r.c2);
    r.flipped = r.area < 0.0;
    if r.flipped {
        let c = r.c1;
        r.c1 = r.c2;
        r.c2 = c;
        r.area = -r.area;
    }
    return r;
}

// Edge functions (weights of corners c0, c1, c2) at p.
fn weights(r: Tri, p: vec2<f32>) -> vec3<f32> {
    return vec3<f32>(edge(r.c1, r.c2, p), edge(r.c2, r.c0, p), edge(r.c0, r.c1, p));
}

fn covers(r: Tri, w: vec3<f32>) -> bool {
    return inside(w.x, r.c1, r.c2) && inside(w.y, r.c2, r.c0) && inside(w.z, r.c0, r.c1);
}

@compute @workgroup_size(64)
fn cover(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if i >= params.count {
        return;
    }
    let t = params.base + i;
    let r = load_tri(t);
    if !(r.area > 0.0) {
        return;
    }
    let lo = min(min(r.c0, r.c1), r.c2);
    let hi = max(max(r.c0, r.c1), r.c2);
    let x0 = max(i32(ceil(lo.x - 0.5)), 0);
    let x1 = min(i32(floor(hi.x - 0.5)), i32(params.width) - 1);
    let y0 = max(i32(ceil(lo.y - 0.5)), 0);
    let y1 = min(i32(floor(hi.y - 0.5)), i32(params.height) - 1);
    for (var y = y0; y <= y1; y++) {
        for (var x = x0; x <= x1; x++) {
            let p = vec2<f32>(f32(x) + 0.5, f32(y) + 0.5);
            if covers(r, weights(r, p)) {
                atomicMin(&ids[u32(y) * params.width + u32(x)], t);
            }
        }
    }
}

@compute @workgroup_size(64)
fn resolve(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if i >= params.count {
        return;
    }
    let texel = params.base + i;
    let x = texel % params.width;
    let y = texel / params.width;
    var t = atomicLoad(&ids[texel]);
    var kind = 1.0;
    if t == NONE {
        kind = 0.0;
        let s = seeds[texel];
        if s != NONE {
            let dx = i32(s % params.width) - i32(x);
            let dy = i32(s / params.width) - i32(y);
            let g = i32(params.gutter);
            if dx * dx + dy * dy <= g * g {
                t = atomicLoad(&ids[s]);
                kind = 2.0;
            }
        }
    }
    if t == NONE {
        out[i * 3u] = vec4<f32>(0.0, 0.0, 0.0, bitcast<f32>(NONE));
        out[i * 3u + 1u] = vec4<f32>(0.0);
        out[i * 3u + 2u] = vec4<f32>(0.0);
        return;
    }
    let r = load_tri(t);
    let p = vec2<f32>(f32(x) + 0.5, f32(y) + 0.5);
    var w = weights(r, p);
    if kind == 2.0 {
        // Clamped to the triangle: negative weights dropped, the rest renormalised.
        w = max(w, vec3<f32>(0.0));
    }
    let sum = w.x + w.y + w.z;
    var b = vec3<f32>(1.0 / 3.0);
    if sum > 0.0 {
        b = w / sum;
    }
    if r.flipped {
        b = vec3<f32>(b.x, b.z, b.y);
    }
    let p0 = verts[r.v.x * 3u].xyz;
    let p1 = verts[r.v.y * 3u].xyz;
    let p2 = verts[r.v.z * 3u].xyz;
    let n0 = verts[r.v.x * 3u + 1u].xyz;
    let n1 = verts[r.v.y * 3u + 1u].xyz;
    let n2 = verts[r.v.z * 3u + 1u].xyz;
    let point = p0 * b.x + p1 * b.y + p2 * b.z;
    var n = n0 * b.x + n1 * b.y + n2 * b.z;
    let len = length(n);
    if len > 1e-20 {
        n = n / len;
    }
    out[i * 3u] = vec4<f32>(point, bitcast<f32>(t));
    out[i * 3u + 1u] = vec4<f32>(n, kind);
    out[i * 3u + 2u] = vec4<f32>(b, 0.0);
}
