//! sRGB8 -> CIE L*a*b* (D65) and the colour difference the decomposition clusters with.

/// A colour in CIE L*a*b* (D65 white), L in [0, 100].
pub type Lab = [f32; 3];

/// sRGB8 decoding to linear [0, 1] (IEC 61966-2-1).
pub fn srgb8_to_linear(v: u8) -> f32 {
    let s = v as f32 / 255.0;
    if s <= 0.040_45 {
        s / 12.92
    } else {
        ((s + 0.055) / 1.055).powf(2.4)
    }
}

/// CIE L*a*b* of an sRGB8 colour.
pub fn srgb8_to_lab(rgb: [u8; 3]) -> Lab {
    let [r, g, b] = rgb.map(srgb8_to_linear);
    // Linear sRGB -> XYZ (D65), normalised by the white point.
    let x = (0.412_456_4 * r + 0.357_576_1 * g + 0.180_437_5 * b) / 0.950_47;
    let y = 0.212_672_9 * r + 0.715_152_2 * g + 0.072_175 * b;
    let z = (0.019_333_9 * r + 0.119_192 * g + 0.950_304_1 * b) / 1.088_83;
    let f = |t: f32| {
        if t > 216.0 / 24389.0 {
            t.cbrt()
        } else {
            (24389.0 / 27.0 * t + 16.0) / 116.0
        }
    };
    let (fx, fy, fz) = (f(x), f(y), f(z));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// CIE76 colour difference (Euclidean distance in L*a*b*).
pub fn delta_e(a: Lab, b: Lab) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Plain k-means in L*a*b* with the given initial centres, `iters` Lloyd iterations; returns the centres
/// and each colour's cluster. An empty cluster keeps its previous centre.
pub fn kmeans(colors: &[Lab], init: &[Lab], iters: usize) -> (Vec<Lab>, Vec<usize>) {
    let mut centres = init.to_vec();
    let mut assign = vec![0usize; colors.len()];
    for _ in 0..iters {
        let mut changed = false;
        for (c, a) in colors.iter().zip(assign.iter_mut()) {
            let mut best = 0;
            let mut best_d = f32::INFINITY;
            for (k, m) in centres.iter().enumerate() {
                let d = delta_e(*c, *m);
                if d < best_d {
                    best_d = d;
                    best = k;
                }
            }
            if *a != best {
                *a = best;
                changed = true;
            }
        }
        let mut sum = vec![[0.0f64; 3]; centres.len()];
        let mut count = vec![0usize; centres.len()];
        for (c, &a) in colors.iter().zip(&assign) {
            for k in 0..3 {
                sum[a][k] += c[k] as f64;
            }
            count[a] += 1;
        }
        for k in 0..centres.len() {
            if count[k] > 0 {
                centres[k] = sum[k].map(|s| (s / count[k] as f64) as f32);
            }
        }
        if !changed {
            break;
        }
    }
    (centres, assign)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lab_of_white_black_and_red() {
        let w = srgb8_to_lab([255, 255, 255]);
        assert!(
            (w[0] - 100.0).abs() < 0.05 && w[1].abs() < 0.05 && w[2].abs() < 0.05,
            "{w:?}"
        );
        let k = srgb8_to_lab([0, 0, 0]);
        assert!(k[0].abs() < 1e-3, "{k:?}");
        // Reference value of sRGB red: L 53.24, a 80.09, b 67.20.
        let r = srgb8_to_lab([255, 0, 0]);
        assert!(
            (r[0] - 53.24).abs() < 0.05 && (r[1] - 80.09).abs() < 0.1 && (r[2] - 67.2).abs() < 0.1,
            "{r:?}"
        );
    }

    #[test]
    fn kmeans_separates_two_groups() {
        let mut c = vec![[10.0, 0.0, 0.0]; 5];
        c.extend(vec![[90.0, 1.0, 0.0]; 7]);
        let (m, a) = kmeans(&c, &[[0.0; 3], [100.0, 0.0, 0.0]], 10);
        assert_eq!(&a[..5], &[0; 5]);
        assert_eq!(&a[5..], &[1; 7]);
        assert!((m[1][0] - 90.0).abs() < 1e-4);
    }
}
