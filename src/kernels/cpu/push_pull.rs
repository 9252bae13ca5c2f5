//! CPU reference of `shaders/push_pull.wgsl`: hole filling of an RGBA8 image (alpha 0 = empty) through a
//! mip pyramid of filled-texel means.

/// Sizes of the pyramid's levels, from `size` down to 1 x 1 (each the ceiling of half the one before).
pub fn level_sizes(size: [u32; 2]) -> Vec<[u32; 2]> {
    let mut out = vec![size];
    let mut s = size;
    while s[0] > 1 || s[1] > 1 {
        s = [s[0].div_ceil(2), s[1].div_ceil(2)];
        out.push(s);
    }
    out
}

fn unpack(c: u32) -> [u32; 4] {
    [c & 0xff, (c >> 8) & 0xff, (c >> 16) & 0xff, c >> 24]
}

/// Entry point `pull`: the level below `src` (`ss` texels), each texel the rounded mean of its filled children.
pub fn pull(src: &[u32], ss: [u32; 2]) -> Vec<u32> {
    let ds = [ss[0].div_ceil(2), ss[1].div_ceil(2)];
    let mut dst = vec![0u32; (ds[0] * ds[1]) as usize];
    for i in 0..dst.len() {
        let x = i as u32 % ds[0];
        let y = i as u32 / ds[0];
        let mut sum = [0u32; 3];
        let mut n = 0u32;
        for b in 0..2 {
            for a in 0..2 {
                let (sx, sy) = (2 * x + a, 2 * y + b);
                if sx >= ss[0] || sy >= ss[1] {
                    continue;
                }
                let c = unpack(src[(sy * ss[0] + sx) as usize]);
                if c[3] == 0 {
                    continue;
                }
                for k in 0..3 {
                    sum[k] += c[k];
                }
                n += 1;
            }
        }
        if n > 0 {
            let m = sum.map(|s| (s + n / 2) / n);
            dst[i] = m[0] | (m[1] << 8) | (m[2] << 16) | (255 << 24);
        }
    }
    dst
}

/// Entry point `push`: empty texels of `dst` (`ds` texels) take their parent in `src` (the coarser level).
pub fn push(dst: &mut [u32], ds: [u32; 2], src: &[u32]) {
    let sw = ds[0].div_ceil(2);
    for i in 0..dst.len() {
        if dst[i] >> 24 != 0 {
            continue;
        }
        let x = i as u32 % ds[0];
        let y = i as u32 / ds[0];
        dst[i] = src[((y / 2) * sw + x / 2) as usize];
    }
}

/// The whole fill: pull every level, then push from the coarsest back down; returns level 0.
pub fn fill(image: &[u32], size: [u32; 2]) -> Vec<u32> {
    let sizes = level_sizes(size);
    let mut levels = vec![image.to_vec()];
    for l in 0..sizes.len() - 1 {
        let next = pull(&levels[l], sizes[l]);
        levels.push(next);
    }
    for l in (0..sizes.len() - 1).rev() {
        let (fine, coarse) = levels.split_at_mut(l + 1);
        push(&mut fine[l], sizes[l], &coarse[0]);
    }
    levels.swap_remove(0)
}
