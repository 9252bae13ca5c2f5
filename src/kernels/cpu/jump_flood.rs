//! CPU reference of `shaders/jump_flood.wgsl`: jump flooding of seed texels on a W x H grid.

use super::texture_bake::NONE;

/// Entry point `init`: each texel whose `src` is not [`NONE`] is its own seed.
pub fn init(src: &[u32]) -> Vec<u32> {
    (0..src.len())
        .map(|t| if src[t] != NONE { t as u32 } else { NONE })
        .collect()
}

/// Entry point `step` with offset `k`.
pub fn step(src: &[u32], size: [u32; 2], k: u32) -> Vec<u32> {
    let (w, h) = (size[0] as i32, size[1] as i32);
    let k = k as i32;
    let mut dst = vec![NONE; src.len()];
    for t in 0..src.len() {
        let x = t as i32 % w;
        let y = t as i32 / w;
        let mut best = NONE;
        let mut best_d = 0;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let qx = x + dx * k;
                let qy = y + dy * k;
                if qx < 0 || qy < 0 || qx >= w || qy >= h {
                    continue;
                }
                let s = src[(qy * w + qx) as usize];
                if s == NONE {
                    continue;
                }
                let ex = (s as i32 % w) - x;
                let ey = (s as i32 / w) - y;
                let d = ex * ex + ey * ey;
                if best == NONE || d < best_d || (d == best_d && s < best) {
                    best = s;
                    best_d = d;
                }
            }
        }
        dst[t] = best;
    }
    dst
}

/// The step offsets for seeds needed within `reach` texels: powers of two from the smallest one >= `reach`
/// down to 1, then 2 and 1 again (JFA+2, which repairs most of the plain scheme's misses).
pub fn steps(reach: u32) -> Vec<u32> {
    let mut k = reach.max(1).next_power_of_two();
    let mut out = Vec::new();
    while k >= 1 {
        out.push(k);
        k /= 2;
    }
    out.extend([2, 1]);
    out
}

/// `init` then every step of [`steps`]`(reach)`.
pub fn flood(src: &[u32], size: [u32; 2], reach: u32) -> Vec<u32> {
    let mut s = init(src);
    for k in steps(reach) {
        s = step(&s, size, k);
    }
    s
}
