//! CPU reference of `shaders/view_render.wgsl`: the analytic reference character
//! ([`super::reference_character`]) seen through a pinhole camera, by sphere tracing, one pixel at a time,
//! the kernel's steps in the kernel's order (see the shader's header for the exact contract).

use super::reference_character::ReferenceParams;
use crate::kernels::view_render::ViewRenderParams;

/// Class value of a pixel whose ray misses.
pub const MISS_CLASS: u32 = 255;
/// RGBA8 of a missed pixel: white, alpha 0.
pub const MISS_RGBA: u32 = 0x00ff_ffff;

/// One rendered pixel, as the kernel writes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pixel {
    /// RGBA8 packed as r | g << 8 | b << 16 | a << 24 (sRGB, straight alpha).
    pub rgba: u32,
    /// Class of the shading point, [`MISS_CLASS`] on a miss.
    pub class: u32,
    /// Ray distance of the shading point, `f32::INFINITY` on a miss.
    pub depth: f32,
    /// Sphere-tracing steps taken.
    pub steps: u32,
}

impl Pixel {
    /// From the kernel's `vec4<u32>`.
    pub fn from_words(w: [u32; 4]) -> Pixel {
        Pixel {
            rgba: w[0],
            class: w[1],
            depth: f32::from_bits(w[2]),
            steps: w[3],
        }
    }

    /// The colour bytes r, g, b, a.
    pub fn bytes(&self) -> [u8; 4] {
        self.rgba.to_le_bytes()
    }
}

/// sRGB byte of a linear value (IEC 61966-2-1), as the kernel rounds it.
pub fn to_srgb8(v: f32) -> u8 {
    let c = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

/// The unit ray direction of pixel index `pix`.
fn ray(p: &ViewRenderParams, pix: u32) -> ([f32; 3], [f32; 3]) {
    let x = (pix % p.width) as f32 + 0.5;
    let y = (pix / p.width) as f32 + 0.5;
    let right = [p.right_x, p.right_y, p.right_z];
    let down = [p.down_x, p.down_y, p.down_z];
    let fwd = [p.fwd_x, p.fwd_y, p.fwd_z];
    let a = (x - p.cx) / p.fx;
    let b = (y - p.cy) / p.fy;
    let d0: [f32; 3] = [0, 1, 2].map(|k| fwd[k] + a * right[k] + b * down[k]);
    let n = (d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2]).sqrt();
    ([p.pos_x, p.pos_y, p.pos_z], d0.map(|v| v / n))
}

/// Renders pixel `pix` of the image `params` describes (`params.base` and `count` are ignored).
pub fn render_pixel(c: &ReferenceParams, params: &ViewRenderParams, pix: u32) -> Pixel {
    let (o, dir) = ray(params, pix);
    let at = |t: f32| [0, 1, 2].map(|k| o[k] + t * dir[k]);
    let mut t = 0.0f32;
    let mut hit = false;
    let mut steps = 0;
    for s in 0..params.max_steps {
        steps = s + 1;
        let d = c.eval_sample(at(t)).sdf;
        if !d.is_finite() {
            break;
        }
        if d < params.hit_eps {
            hit = true;
            break;
        }
        t += d;
        if t.is_nan() || t > params.max_depth {
            break;
        }
    }
    if !hit {
        return Pixel {
            rgba: MISS_RGBA,
            class: MISS_CLASS,
            depth: f32::INFINITY,
            steps,
        };
    }
    let depth = t + params.hit_eps;
    let s = c.eval_sample(at(depth));
    let mut best = 0;
    for k in 1..s.semantics.len() {
        if s.semantics[k] > s.semantics[best] {
            best = k;
        }
    }
    let [r, g, b] = s.rgb.map(to_srgb8);
    Pixel {
        rgba: u32::from_le_bytes([r, g, b, 255]),
        class: best as u32,
        depth,
        steps,
    }
}

/// Renders every pixel of a `params.width` x `height` image.
pub fn render(c: &ReferenceParams, params: &ViewRenderParams, height: u32) -> Vec<Pixel> {
    (0..params.width * height)
        .map(|pix| render_pixel(c, params, pix))
        .collect()
}
