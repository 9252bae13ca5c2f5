// The weight operand `w` (binding 1) of the matmul and conv2d kernels as float16: two IEEE halves per u32,
// element 2j in the low 16 bits of word j (Tensor::from_slice_f16). Widened to f32 on load, so every product
// and sum stays f32. Its twin shared/weight_f32.wgsl has the same `wload`.

@group(0) @binding(1) var<storage, read> w: array<u32>;

fn wload(i: u32) -> f32 {
    let pair = unpack2x16float(w[i >> 1u]);
    return select(pair.x, pair.y, (i & 1u) != 0u);
}
