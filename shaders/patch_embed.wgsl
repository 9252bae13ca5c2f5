// ViT patch embedding: Conv2d(3, d, p, stride p) on images [n, 3, h, w] -> tokens [n, gh*gw, d] (row-major
// patch grid). Each workgroup handles 4 consecutive tokens (over all views): their patches go to workgroup
// memory once, then each lane computes output channels o = lid, lid + 256, ... for the 4 tokens, so every
// weight value read serves 4 tokens. k = (c, ky, kx) flattened, the weight's inner layout. p <= 16.

struct Params {
    total: u32,
    tokens: u32,
    gw: u32,
    h: u32,
    w: u32,
    p: u32,
    d: u32,
    _p0: u32,
}

@group(0) @binding(0) var<storage, read> img: array<f32>;
@group(0) @binding(1) var<storage, read> weight: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;
var<workgroup> cache: array<f32, 3072>;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let t0 = (wid.x + wid.y * nwg.x) * 4u;
    let p = params.p;
    let pp = p * p;
    let kk = 3u * pp;
    for (var e = lid; e < 4u * kk; e = e + 256u) {
        let tt = t0 + e / kk;
        var v = 0.0;
        if tt < params.total {
            let k = e % kk;
            let view = tt / params.tokens;
            let t = tt % params.tokens;
            let ty = t / params.gw;
            let tx = t % params.gw;
            let c = k / pp;
            let ky = (k / p) % p;
            let kx = k % p;
            v = img[((view * 3u + c) * params.h + ty * p + ky) * params.w + tx * p + kx];
        }
        cache[e] = v;
    }
    workgroupBarrier();
    for (var o = lid; o < params.d; o = o + 256u) {
        var acc = vec4<f32>(0.0);
        let wrow = o * kk;
        for (var k = 0u; k < kk; k = k + 1u) {
            let wv = weight[wrow + k];
            acc = acc + vec4<f32>(cache[k], cache[kk + k], cache[2u * kk + k], cache[3u * kk + k]) * wv;
        }
        let bo = bias[o];
        for (var i = 0u; i < 4u; i = i + 1u) {
            if t0 + i < params.total {
                out[(t0 + i) * params.d + o] = acc[i] + bo;
            }
        }
    }
}
