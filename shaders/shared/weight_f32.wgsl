// The weight operand `w` (binding 1) of the matmul and conv2d kernels as float32, one value per element.
// Its twin shared/weight_f16.wgsl has the same `wload`; the templates pick one per variant (`W16`).

@group(0) @binding(1) var<storage, read> w: array<f32>;

fn wload(i: u32) -> f32 {
    return w[i];
}
