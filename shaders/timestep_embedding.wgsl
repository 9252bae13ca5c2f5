// Sinusoidal timestep embedding, diffusers `get_timestep_embedding`: for timestep t (row b) and
// i = 0..half-1, f_i = exp(-ln(max_period) * i / (half - downscale_freq_shift)), a_i = scale * (t * f_i);
// the row is cat(sin a, cos a), or cat(cos a, sin a) with `flip` (flip_sin_to_cos), and a zero column when
// `dim` is odd. Every step in f32 in torch's order (the exponent product, the division, exp, t * f, scale),
// so the arguments a_i are the ones the original computes up to exp's last bit; sin/cos then see an argument
// reduced to [-pi, pi] here first, since drivers only promise their accuracy there (t ~ 1000 gives a_0 ~ 1000).
// One output value per invocation over a 1-D or 2-D grid (i = gid.x + gid.y * nwg.x * 256).

struct Params {
    // batch * dim.
    n: u32,
    dim: u32,
    half: u32,
    flip: u32,
    // -ln(max_period), rounded to f32 (a Python float times a float32 arange in torch).
    neg_log_max_period: f32,
    // half - downscale_freq_shift, rounded to f32.
    denom: f32,
    scale: f32,
    _p0: u32,
}

@group(0) @binding(0) var<storage, read> timesteps: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

var<immediate> params: Params;

// 2 pi = TWO_PI_HI + TWO_PI_MID + TWO_PI_LO (Cody-Waite). TWO_PI_HI has 12 significant bits, so k * TWO_PI_HI
// and a - k * TWO_PI_HI are exact for |k| < 2^12 (|a| < ~25000).
const TWO_PI_HI: f32 = 6.28125;
const TWO_PI_MID: f32 = 0.0019353071693331003;
const TWO_PI_LO: f32 = 1.0253131677018246e-11;
const INV_TWO_PI: f32 = 0.15915494309189535;

// exp(x) for x in [-ln(max_period), 0] from basic arithmetic only (Cephes `expf`: x = n ln2 + r, |r| <= ln2/2,
// a degree-7 polynomial, relative error ~1.5e-7), so every driver gives the same frequencies: Vulkan lets a
// driver's exp be off by 3 + 2|x| ulp, and one ulp of f moves a ~1000 argument by 6e-5.
fn exp_accurate(x: f32) -> f32 {
    let n = round(x * 1.44269504088896341);
    let r = (x - n * 0.693359375) - n * -2.12194440e-4;
    let z = r * r;
    let p = (((((1.9875691500e-4 * r + 1.3981999507e-3) * r + 8.3334519073e-3) * r + 4.1665795894e-2) * r
        + 1.6666665459e-1) * r + 5.0000001201e-1) * z + r + 1.0;
    return ldexp(p, i32(n));
}

fn reduce_two_pi(a: f32) -> f32 {
    let k = round(a * INV_TWO_PI);
    return ((a - k * TWO_PI_HI) - k * TWO_PI_MID) - k * TWO_PI_LO;
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if i >= params.n {
        return;
    }
    let b = i / params.dim;
    let j = i % params.dim;
    let half = params.half;
    if j >= 2u * half {
        // The zero pad of an odd dim.
        out[i] = 0.0;
        return;
    }
    // Column of cat(sin, cos) this output takes: flip swaps the halves.
    var k = j;
    if params.flip != 0u {
        k = (j + half) % (2u * half);
    }
    let idx = k % half;
    let exponent = params.neg_log_max_period * f32(idx) / params.denom;
    let f = exp_accurate(exponent);
    let a = reduce_two_pi(params.scale * (timesteps[b] * f));
    if k < half {
        out[i] = sin(a);
    } else {
        out[i] = cos(a);
    }
}
