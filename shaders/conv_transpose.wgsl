// ConvTranspose2d(cin, cout, kernel 2, stride 2) from channels-last tokens x [n, h*w, cin] to
// out [n, cout, 2h, 2w]: out[o, 2y+i, 2x+j] = b[o] + sum_c x[c, y, x] * W[c, o, i, j].
// Stride = kernel, so every output pixel comes from exactly one token: one workgroup per token, its cin
// values in workgroup memory, lanes over k = (o, i, j), the weight's contiguous inner index, so the
// weight reads of a lane group are contiguous. cin <= 2048.

struct Params {
    total: u32,
    h: u32,
    w: u32,
    cin: u32,
    cout: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> weight: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;
var<workgroup> xs: array<f32, 2048>;

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let token = wid.x + wid.y * nwg.x;
    let valid = token < params.total;
    let cin = params.cin;
    for (var c = lid; c < cin; c = c + 64u) {
        var v = 0.0;
        if valid {
            v = x[token * cin + c];
        }
        xs[c] = v;
    }
    workgroupBarrier();
    if !valid {
        return;
    }
    let hw = params.h * params.w;
    let view = token / hw;
    let t = token % hw;
    let y = t / params.w;
    let xx = t % params.w;
    let k4 = params.cout * 4u;
    let oh = 2u * params.h;
    let ow = 2u * params.w;
    for (var k = lid; k < k4; k = k + 64u) {
        var acc = 0.0;
        for (var c = 0u; c < cin; c = c + 1u) {
            acc = acc + xs[c] * weight[c * k4 + k];
        }
        let o = k / 4u;
        let i = (k / 2u) % 2u;
        let j = k % 2u;
        out[((view * params.cout + o) * oh + 2u * y + i) * ow + 2u * xx + j] = acc + bias[o];
    }
}
