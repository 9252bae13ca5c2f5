// Parameters shared by the two conv2d kernels (templates/conv2d.wgsl and templates/conv2d_broadcast.wgsl),
// `Conv2dParams` in src/kernels/conv2d.rs. Only pad_top/pad_left are needed: bottom/right padding is implied
// by the output size (rows past the input read 0).

struct Params {
    n: u32,
    cin: u32,
    h: u32,
    w: u32,
    cout: u32,
    oh: u32,
    ow: u32,
    kh: u32,
    kw: u32,
    stride: u32,
    pad_top: u32,
    pad_left: u32,
    // bit 0: add bias; bit 1: add res; bit 2: x channels-last; bit 3: out and res channels-last.
    flags: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

var<immediate> params: Params;
