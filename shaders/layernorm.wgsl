// LayerNorm over rows of `dim` values (biased variance, as PyTorch), optionally followed by the adaLN
// modulation y * (1 + scale[g]) + shift[g] with g = row / rows_per_group.
// One workgroup per row (2-D grid: row = wid.x + wid.y * nwg.x); mean and variance by two workgroup tree
// reductions, the variance around the mean (not E[x^2] - mean^2, which cancels badly in f32).
// Workgroups past the last row (2-D grid padding) still take part in the barriers but write nothing.

struct Params {
    rows: u32,
    dim: u32,
    eps: f32,
    modulate: u32,
    rows_per_group: u32,
    stride: u32,
    shift_off: u32,
    scale_off: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> beta: array<f32>;
// The [groups, 4*dim] adaLN output (shift and scale at element offsets), or any buffer when not modulating.
@group(0) @binding(3) var<storage, read> ada: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;
#include "shared/workgroup_sum.wgsl"


@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = wid.x + wid.y * nwg.x;
    let valid = row < params.rows;
    let dim = params.dim;
    let base = row * dim;

    var s = 0.0;
    if valid {
        for (var j = lid; j < dim; j = j + 256u) {
            s = s + x[base + j];
        }
    }
    let mean = workgroup_sum(lid, s) / f32(dim);

    var q = 0.0;
    if valid {
        for (var j = lid; j < dim; j = j + 256u) {
            let dv = x[base + j] - mean;
            q = q + dv * dv;
        }
    }
    let variance = workgroup_sum(lid, q) / f32(dim);
    let rstd = 1.0 / sqrt(variance + params.eps);

    if valid {
        let g = row / max(params.rows_per_group, 1u);
        let mbase = g * params.stride;
        for (var j = lid; j < dim; j = j + 256u) {
            var y = (x[base + j] - mean) * rstd * gamma[j] + beta[j];
            if params.modulate != 0u {
                y = y * (1.0 + ada[params.scale_off + mbase + j]) + ada[params.shift_off + mbase + j];
            }
            out[base + j] = y;
        }
    }
}
