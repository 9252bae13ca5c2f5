// Parameters, bindings and epilogue shared by the two matmul kernels (templates/matmul.wgsl and
// templates/matmul_broadcast.wgsl).
// Needs shared/activation.wgsl; each kernel declares x (binding 0), and w (binding 1) comes from
// shared/weight_f32.wgsl or shared/weight_f16.wgsl.

struct Params {
    m: u32,
    n: u32,
    k: u32,
    ldx: u32,
    x_off: u32,
    ldy: u32,
    y_off: u32,
    ldr: u32,
    r_off: u32,
    // bit 0: add bias; bit 1: add r; bit 2: add the previous value of y (in-place residual `y += ...`).
    flags: u32,
    act: u32,
    _p0: u32,
}

@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read> res: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

var<immediate> params: Params;

// y(r, c) = act(v + bias[c]) (+ r(r, c)) (+ y(r, c)); columns past n are dropped (the caller checks rows).
fn store(r: u32, c: u32, acc: f32) {
    if c >= params.n {
        return;
    }
    var v = acc;
    if (params.flags & 1u) != 0u {
        v = v + bias[c];
    }
    v = apply_act(params.act, v);
    if (params.flags & 2u) != 0u {
        v = v + res[params.r_off + r * params.ldr + c];
    }
    let yi = params.y_off + r * params.ldy + c;
    if (params.flags & 4u) != 0u {
        v = v + y[yi];
    }
    y[yi] = v;
}
