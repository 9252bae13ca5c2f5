// GroupNorm over [N, C, HW] (NCHW, contiguous) with G groups of C/G channels, as torch.nn.GroupNorm: biased
// variance, (x - mean) / sqrt(var + eps) * gamma[c] + beta[c], then SiLU when `silu` is 1 (the UNet's
// `SiLU(GN x)`, fused so the normalised tensor is never written).
// One workgroup per (n, group) (2-D grid: ng = wid.x + wid.y * nwg.x); a group's C/G * HW values are
// contiguous. Mean and variance by two workgroup tree reductions, the variance around the mean (not
// E[x^2] - mean^2, which cancels badly in f32). Workgroups past the last group (grid padding) still take
// part in the barriers but write nothing.

struct Params {
    // N * G.
    n_groups: u32,
    // Channels per group.
    cpg: u32,
    // H * W.
    hw: u32,
    // C (gamma/beta index = (ng % G) * cpg + local channel).
    channels: u32,
    eps: f32,
    silu: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> beta: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;
#include "shared/workgroup_sum.wgsl"

#include "shared/activation.wgsl"


@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let ng = wid.x + wid.y * nwg.x;
    let valid = ng < params.n_groups;
    let hw = params.hw;
    let count = params.cpg * hw;
    let base = ng * count;

    var s = 0.0;
    if valid {
        for (var j = lid; j < count; j = j + 256u) {
            s = s + x[base + j];
        }
    }
    let mean = workgroup_sum(lid, s) / f32(count);

    var q = 0.0;
    if valid {
        for (var j = lid; j < count; j = j + 256u) {
            let dv = x[base + j] - mean;
            q = q + dv * dv;
        }
    }
    let variance = workgroup_sum(lid, q) / f32(count);
    let rstd = 1.0 / sqrt(variance + params.eps);

    if valid {
        let groups = params.channels / params.cpg;
        let c0 = (ng % groups) * params.cpg;
        for (var j = lid; j < count; j = j + 256u) {
            let c = c0 + j / hw;
            var y = (x[base + j] - mean) * rstd * gamma[c] + beta[c];
            if params.silu != 0u {
                y = silu(y);
            }
            out[base + j] = y;
        }
    }
}
