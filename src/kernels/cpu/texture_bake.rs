//! CPU reference of `shaders/texture_bake.wgsl`: UV-space rasterisation of a mesh with the top-left rule,
//! and the per-texel resolve (triangle, barycentrics, interpolated point and normal, gutter texels).

/// No triangle / no seed.
pub const NONE: u32 = u32::MAX;

/// A texel as `resolve` writes it (3 vec4: point + triangle bits, normal + kind, barycentrics).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Texel {
    /// Triangle id, [`NONE`] for an empty texel.
    pub tri: u32,
    /// 0 empty, 1 covered, 2 gutter (the nearest covered texel's triangle, clamped barycentrics).
    pub kind: u32,
    /// Barycentrics of the triangle's three corners (in index order).
    pub bary: [f32; 3],
    /// Interpolated point.
    pub point: [f32; 3],
    /// Interpolated unit normal.
    pub normal: [f32; 3],
}

impl Texel {
    /// Decodes the kernel's 3 vec4 per texel.
    pub fn from_words(w: &[[f32; 4]]) -> Texel {
        Texel {
            tri: w[0][3].to_bits(),
            kind: w[1][3] as u32,
            bary: [w[2][0], w[2][1], w[2][2]],
            point: [w[0][0], w[0][1], w[0][2]],
            normal: [w[1][0], w[1][1], w[1][2]],
        }
    }
}

/// `edge`: the edge function of (a, b) at p from the endpoints in lexicographic order, signed for a -> b.
pub fn edge(a: [f32; 2], b: [f32; 2], p: [f32; 2]) -> f32 {
    let (mut q0, mut q1, mut s) = (a, b, 1.0f32);
    if b[0] < a[0] || (b[0] == a[0] && b[1] < a[1]) {
        q0 = b;
        q1 = a;
        s = -1.0;
    }
    s * ((q1[0] - q0[0]) * (p[1] - q0[1]) - (q1[1] - q0[1]) * (p[0] - q0[0]))
}

/// `owned`: whether a centre exactly on edge a -> b of a positively oriented triangle is the triangle's.
pub fn owned(a: [f32; 2], b: [f32; 2]) -> bool {
    let d = [b[0] - a[0], b[1] - a[1]];
    d[1] > 0.0 || (d[1] == 0.0 && d[0] < 0.0)
}

fn inside(w: f32, a: [f32; 2], b: [f32; 2]) -> bool {
    w > 0.0 || (w == 0.0 && owned(a, b))
}

/// `Tri`: a triangle's vertices and positively oriented texel-space corners.
#[derive(Debug, Clone, Copy)]
pub struct Tri {
    /// Vertex indices.
    pub v: [u32; 3],
    /// Corners (c1 and c2 swapped when `flipped`).
    pub c: [[f32; 2]; 3],
    /// Whether the UV winding was negative.
    pub flipped: bool,
    /// Twice the texel-space area (>= 0 after orientation).
    pub area: f32,
}

/// `load_tri`.
pub fn load_tri(uvs: &[[f32; 2]], indices: &[u32], size: [u32; 2], t: usize) -> Tri {
    let v = [indices[t * 3], indices[t * 3 + 1], indices[t * 3 + 2]];
    let tex = |i: u32| {
        let uv = uvs[i as usize];
        [uv[0] * size[0] as f32, uv[1] * size[1] as f32]
    };
    let mut c = [tex(v[0]), tex(v[1]), tex(v[2])];
    let mut area = edge(c[0], c[1], c[2]);
    let flipped = area < 0.0;
    if flipped {
        c.swap(1, 2);
        area = -area;
    }
    Tri {
        v,
        c,
        flipped,
        area,
    }
}

/// `weights`: the edge functions of corners c0, c1, c2 at p.
pub fn weights(r: &Tri, p: [f32; 2]) -> [f32; 3] {
    [
        edge(r.c[1], r.c[2], p),
        edge(r.c[2], r.c[0], p),
        edge(r.c[0], r.c[1], p),
    ]
}

/// `covers`.
pub fn covers(r: &Tri, w: [f32; 3]) -> bool {
    inside(w[0], r.c[1], r.c[2]) && inside(w[1], r.c[2], r.c[0]) && inside(w[2], r.c[0], r.c[1])
}

/// Entry point `cover` over every triangle: the triangle id owning each texel ([`NONE`] if none).
pub fn cover(uvs: &[[f32; 2]], indices: &[u32], size: [u32; 2]) -> Vec<u32> {
    let (w, h) = (size[0] as i32, size[1] as i32);
    let mut ids = vec![NONE; (size[0] * size[1]) as usize];
    for t in 0..indices.len() / 3 {
        let r = load_tri(uvs, indices, size, t);
        if r.area.is_nan() || r.area <= 0.0 {
            continue;
        }
        let lo = [0, 1].map(|a| r.c[0][a].min(r.c[1][a]).min(r.c[2][a]));
        let hi = [0, 1].map(|a| r.c[0][a].max(r.c[1][a]).max(r.c[2][a]));
        let x0 = ((lo[0] - 0.5).ceil() as i32).max(0);
        let x1 = ((hi[0] - 0.5).floor() as i32).min(w - 1);
        let y0 = ((lo[1] - 0.5).ceil() as i32).max(0);
        let y1 = ((hi[1] - 0.5).floor() as i32).min(h - 1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let p = [x as f32 + 0.5, y as f32 + 0.5];
                if covers(&r, weights(&r, p)) {
                    let k = (y * w + x) as usize;
                    ids[k] = ids[k].min(t as u32);
                }
            }
        }
    }
    ids
}

/// Entry point `resolve` for texels `base..base + count`, given `cover`'s ids and jump_flood's seeds.
#[allow(clippy::too_many_arguments)]
pub fn resolve(
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    uvs: &[[f32; 2]],
    indices: &[u32],
    ids: &[u32],
    seeds: &[u32],
    size: [u32; 2],
    gutter: u32,
    base: usize,
    count: usize,
) -> Vec<Texel> {
    let width = size[0];
    let mut out = vec![Texel::default(); count];
    for i in 0..count {
        let texel = base + i;
        let x = texel as u32 % width;
        let y = texel as u32 / width;
        let mut t = ids[texel];
        let mut kind = 1;
        if t == NONE {
            kind = 0;
            let s = seeds[texel];
            if s != NONE {
                let dx = (s % width) as i32 - x as i32;
                let dy = (s / width) as i32 - y as i32;
                let g = gutter as i32;
                if dx * dx + dy * dy <= g * g {
                    t = ids[s as usize];
                    kind = 2;
                }
            }
        }
        if t == NONE {
            out[i] = Texel {
                tri: NONE,
                ..Default::default()
            };
            continue;
        }
        let r = load_tri(uvs, indices, size, t as usize);
        let p = [x as f32 + 0.5, y as f32 + 0.5];
        let mut w = weights(&r, p);
        if kind == 2 {
            w = w.map(|v| v.max(0.0));
        }
        let sum = w[0] + w[1] + w[2];
        let mut b = [1.0f32 / 3.0; 3];
        if sum > 0.0 {
            b = w.map(|v| v / sum);
        }
        if r.flipped {
            b = [b[0], b[2], b[1]];
        }
        let [v0, v1, v2] = r.v.map(|v| v as usize);
        let mut point = [0f32; 3];
        let mut n = [0f32; 3];
        for a in 0..3 {
            point[a] = positions[v0][a] * b[0] + positions[v1][a] * b[1] + positions[v2][a] * b[2];
            n[a] = normals[v0][a] * b[0] + normals[v1][a] * b[1] + normals[v2][a] * b[2];
        }
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 1e-20 {
            n = n.map(|v| v / len);
        }
        out[i] = Texel {
            tri: t,
            kind,
            bary: b,
            point,
            normal: n,
        };
    }
    out
}
