//! A UV atlas per layer, with uvunwrap (pure Rust; BENCHMARKS.md "UV atlas" says why this crate): charts
//! grown by normal deviation, flattened with LSCM + ARAP, packed by shape onto one square page with a
//! gutter of empty texels around every chart. Vertices on chart seams are duplicated; every render vertex
//! keeps the attributes of the vertex it came from and records it in [`Mesh::weld`].

use super::Mesh;
use crate::{Error, Result};

/// Smallest texture edge the atlas accepts, in texels.
pub const MIN_TEXTURE_SIZE: u32 = 64;
/// Largest texture edge the atlas accepts, in texels.
pub const MAX_TEXTURE_SIZE: u32 = 4096;

/// How to unwrap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtlasOptions {
    /// Edge of the square texture the UVs address, in texels: 64..=4096 and a multiple of 4 (4x4 blocks of
    /// compressed formats).
    pub texture_size: u32,
    /// Empty texels around each chart: charts are at least twice this apart and this far from the edges.
    pub padding_texels: u32,
    /// Largest angle in degrees between a face normal and its chart's average normal, in (0, 90).
    pub max_chart_angle: f32,
    /// Largest ratio between a triangle's share of the UV area and its share of the surface area before a
    /// chart is split, >= 1.
    pub max_area_distortion: f32,
}

/// The default texture edge: 2048 texels.
pub const DEFAULT_TEXTURE_SIZE: u32 = 2048;

impl Default for AtlasOptions {
    fn default() -> Self {
        AtlasOptions {
            texture_size: DEFAULT_TEXTURE_SIZE,
            padding_texels: 4,
            // 85 instead of uvunwrap's 70: fewer charts and seam vertices and more utilisation on all three
            // layers at the same stretch (BENCHMARKS.md "UV atlas"). The distortion bound is uvunwrap's
            // (16 changed nothing measurable).
            max_chart_angle: 85.0,
            max_area_distortion: 4.0,
        }
    }
}

impl AtlasOptions {
    /// Checks every value, naming the offending one.
    pub fn validate(&self) -> Result<()> {
        let s = self.texture_size;
        if !(MIN_TEXTURE_SIZE..=MAX_TEXTURE_SIZE).contains(&s) {
            return Err(Error::invalid(format!(
                "texture size {s} is out of range ({MIN_TEXTURE_SIZE}..={MAX_TEXTURE_SIZE} texels)"
            )));
        }
        if s % 4 != 0 {
            return Err(Error::invalid(format!(
                "texture size {s} is not a multiple of 4 (compressed textures use 4x4 blocks)"
            )));
        }
        if self.padding_texels == 0 || u64::from(self.padding_texels) * 4 >= u64::from(s) {
            return Err(Error::invalid(format!(
                "atlas padding of {} texels must be at least 1 and under a quarter of the texture size {s}",
                self.padding_texels
            )));
        }
        if !(self.max_chart_angle > 0.0 && self.max_chart_angle < 90.0) {
            return Err(Error::invalid(format!(
                "atlas chart angle {} must be in (0, 90) degrees",
                self.max_chart_angle
            )));
        }
        if !(self.max_area_distortion >= 1.0 && self.max_area_distortion.is_finite()) {
            return Err(Error::invalid(format!(
                "atlas area distortion {} must be >= 1",
                self.max_area_distortion
            )));
        }
        Ok(())
    }

    fn uvunwrap(&self) -> uvunwrap::Options {
        uvunwrap::Options {
            max_chart_angle: self.max_chart_angle,
            max_area_distortion: self.max_area_distortion,
            density: uvunwrap::Density::Auto {
                page_size: self.texture_size,
            },
            padding: self.padding_texels,
            ..Default::default()
        }
    }
}

/// What [`unwrap`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AtlasStats {
    /// Charts.
    pub charts: usize,
    /// Fraction of the square texture's texels covered by chart surface.
    pub utilisation: f32,
    /// Atlas pages (always 1: [`unwrap`] refuses more).
    pub pages: u32,
    /// Sander's area-weighted L2 stretch, normalised so 1 is an isometry up to scale.
    pub stretch: f32,
    /// Texels per model unit.
    pub texels_per_unit: f32,
    /// Vertices before (welded) and after (split at seams).
    pub vertices_before: usize,
    /// Vertices after.
    pub vertices_after: usize,
    /// Wall time in seconds.
    pub time_s: f64,
}

/// Sander's L2 stretch of `mesh` with its UVs: the root mean square of the singular values of each
/// triangle's map from the surface to UV space, weighted by surface area and divided by the root of the
/// UV-to-surface area ratio, so any isometry up to a uniform scale gives 1. Triangles without area in
/// either space are skipped.
pub fn l2_stretch(mesh: &Mesh) -> f32 {
    let (mut sum, mut area3, mut area2) = (0.0f64, 0.0f64, 0.0f64);
    for t in mesh.indices.chunks_exact(3) {
        let p = [0, 1, 2].map(|k| mesh.positions[t[k] as usize].map(f64::from));
        let q = [0, 1, 2].map(|k| mesh.uvs[t[k] as usize].map(f64::from));
        let au = ((q[1][0] - q[0][0]) * (q[2][1] - q[0][1])
            - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]))
            / 2.0;
        let e1 = [0, 1, 2].map(|a| p[1][a] - p[0][a]);
        let e2 = [0, 1, 2].map(|a| p[2][a] - p[0][a]);
        let c = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let a3 = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() / 2.0;
        if au.abs() < 1e-300 || a3 < 1e-300 {
            continue;
        }
        // dp/du and dp/dv of the inverse map (Sander et al. 2001).
        let (s1, s2, s3) = (q[0][0], q[1][0], q[2][0]);
        let (t1, t2, t3) = (q[0][1], q[1][1], q[2][1]);
        let a2 = 2.0 * au;
        let ss = [0, 1, 2]
            .map(|a| (p[0][a] * (t2 - t3) + p[1][a] * (t3 - t1) + p[2][a] * (t1 - t2)) / a2);
        let st = [0, 1, 2]
            .map(|a| (p[0][a] * (s3 - s2) + p[1][a] * (s1 - s3) + p[2][a] * (s2 - s1)) / a2);
        let a = ss.iter().map(|x| x * x).sum::<f64>();
        let c2 = st.iter().map(|x| x * x).sum::<f64>();
        sum += a3 * (a + c2) / 2.0;
        area3 += a3;
        area2 += au.abs();
    }
    if area3 == 0.0 {
        return 0.0;
    }
    ((sum / area3) * (area2 / area3)).sqrt() as f32
}

/// Unwraps `mesh` into one square atlas page of `opts.texture_size` texels. The result has the input's
/// triangles in the input's order, with indices into the new vertices; seam vertices are duplicated, each
/// render vertex copies the position, normal and colour of input vertex `weld[i]` and has a UV in glTF's
/// convention (`(0, 0)` is the top-left corner of the image, v grows downwards). Errors name the texture
/// size when the charts do not fit one page.
pub fn unwrap(mesh: &Mesh, opts: &AtlasOptions) -> Result<(Mesh, AtlasStats)> {
    opts.validate()?;
    let t0 = std::time::Instant::now();
    let n = mesh.positions.len();
    if mesh.normals.len() != n || mesh.colors.len() != n {
        return Err(Error::internal(format!(
            "atlas: {n} positions, {} normals, {} colours",
            mesh.normals.len(),
            mesh.colors.len()
        )));
    }
    if mesh.indices.is_empty() {
        let stats = AtlasStats {
            pages: 1,
            vertices_before: n,
            ..Default::default()
        };
        let out = Mesh {
            uvs: Vec::new(),
            weld: Vec::new(),
            ..mesh.clone()
        };
        return Ok((out, stats));
    }
    let input = uvunwrap::MeshInput::new(&mesh.positions, &mesh.indices);
    let atlas = uvunwrap::generate(&[input], &opts.uvunwrap()).map_err(|e| match e {
        uvunwrap::Error::InvalidOption { .. } => Error::invalid(format!("atlas: {e}")),
        _ => Error::internal(format!("atlas: {e}")),
    })?;
    let size = opts.texture_size;
    if atlas.page_count > 1 || atlas.width > size || atlas.height > size {
        return Err(Error::invalid(format!(
            "texture size {size}: the {} charts with {} texels of padding need {} pages of {}x{} texels; \
             give a larger texture size",
            atlas.chart_count, opts.padding_texels, atlas.page_count, atlas.width, atlas.height
        )));
    }
    let out_mesh = atlas
        .meshes
        .into_iter()
        .next()
        .ok_or_else(|| Error::internal("atlas: no output mesh"))?;
    // uvunwrap's v already grows with the texel row (row 0 at the top, glTF's convention), but its page is
    // cropped to the rows used: rescale to the whole square texture.
    let (sx, sy) = (
        atlas.width as f32 / size as f32,
        atlas.height as f32 / size as f32,
    );
    let mut out = Mesh {
        indices: out_mesh.indices,
        ..Default::default()
    };
    for v in &out_mesh.vertices {
        let w = v.xref as usize;
        out.positions.push(mesh.positions[w]);
        out.normals.push(mesh.normals[w]);
        out.colors.push(mesh.colors[w]);
        out.uvs.push([
            (v.uv[0] * sx).clamp(0.0, 1.0),
            (v.uv[1] * sy).clamp(0.0, 1.0),
        ]);
        out.weld.push(v.xref);
    }
    let stats = AtlasStats {
        charts: atlas.chart_count as usize,
        utilisation: atlas.utilization * sx * sy,
        pages: atlas.page_count,
        stretch: l2_stretch(&out),
        texels_per_unit: atlas.texels_per_unit,
        vertices_before: n,
        vertices_after: out.positions.len(),
        time_s: t0.elapsed().as_secs_f64(),
    };
    Ok((out, stats))
}

/// Smallest `normal . front` (front: the output frame's +z) of a face-chart triangle: cos 60 degrees.
pub const FACE_CHART_MIN_FACING: f32 = 0.5;
/// Texel density of the face chart relative to the rest of the atlas.
pub const FACE_CHART_DENSITY: f32 = 2.0;

/// The face chart of a layer's atlas (see [`unwrap_with_face_chart`]): the front camera's orthographic
/// projection of the face, `uv = (scale * x + offset[0], offset[1] - scale * y)` for an output-frame point
/// `(x, y, z)`.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceChart {
    /// The chart's triangles (indices into the mesh's triangles, ascending).
    pub triangles: Vec<u32>,
    /// UV units per output-frame unit.
    pub scale: f32,
    /// The UV of the output-frame point `(0, 0, z)`.
    pub offset: [f32; 2],
    /// The chart's square region of the texture: `[u0, v0, u1, v1]`.
    pub rect: [f32; 4],
}

impl FaceChart {
    /// The chart's UV of output-frame point `p`.
    pub fn uv(&self, p: [f32; 3]) -> [f32; 2] {
        [
            self.scale * p[0] + self.offset[0],
            self.offset[1] - self.scale * p[1],
        ]
    }

    /// The output-frame `(x, y)` that the chart maps to `uv`.
    pub fn xy(&self, uv: [f32; 2]) -> [f32; 2] {
        [
            (uv[0] - self.offset[0]) / self.scale,
            (self.offset[1] - uv[1]) / self.scale,
        ]
    }
}

/// The face chart's triangles of `mesh`: those whose three vertices have class `face_class` in `classes`
/// and whose normal faces the front (`normal . +z > FACE_CHART_MIN_FACING`), the largest such region
/// connected through shared edges (by area). Ascending; empty when there is none.
pub fn face_chart_triangles(mesh: &Mesh, classes: &[u8], face_class: u8) -> Vec<u32> {
    let nt = mesh.n_triangles();
    let area_z = |t: usize| {
        let p = [0, 1, 2].map(|k| mesh.positions[mesh.indices[3 * t + k] as usize]);
        let e1 = [0, 1, 2].map(|a| p[1][a] - p[0][a]);
        let e2 = [0, 1, 2].map(|a| p[2][a] - p[0][a]);
        let c = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let l = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        (l / 2.0, if l > 0.0 { c[2] / l } else { 0.0 })
    };
    let keep: Vec<bool> = (0..nt)
        .map(|t| {
            (0..3).all(|k| classes.get(mesh.indices[3 * t + k] as usize) == Some(&face_class))
                && area_z(t).1 > FACE_CHART_MIN_FACING
        })
        .collect();
    // Components through shared (undirected) edges.
    let mut edges: std::collections::HashMap<(u32, u32), Vec<u32>> = Default::default();
    for t in (0..nt).filter(|&t| keep[t]) {
        for k in 0..3 {
            let (a, b) = (mesh.indices[3 * t + k], mesh.indices[3 * t + (k + 1) % 3]);
            edges
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push(t as u32);
        }
    }
    let mut comp = vec![u32::MAX; nt];
    let mut best: (f32, u32) = (0.0, u32::MAX);
    let mut n_comp = 0u32;
    for seed in (0..nt).filter(|&t| keep[t]) {
        if comp[seed] != u32::MAX {
            continue;
        }
        let id = n_comp;
        n_comp += 1;
        comp[seed] = id;
        let mut stack = vec![seed];
        let mut area = 0.0;
        while let Some(t) = stack.pop() {
            area += area_z(t).0;
            for k in 0..3 {
                let (a, b) = (mesh.indices[3 * t + k], mesh.indices[3 * t + (k + 1) % 3]);
                for &u in &edges[&(a.min(b), a.max(b))] {
                    if comp[u as usize] == u32::MAX {
                        comp[u as usize] = id;
                        stack.push(u as usize);
                    }
                }
            }
        }
        if area > best.0 {
            best = (area, id);
        }
    }
    (0..nt as u32)
        .filter(|&t| comp[t as usize] == best.1 && best.1 != u32::MAX)
        .collect()
}

/// [`unwrap`] with the face as one chart of its own: the triangles of [`face_chart_triangles`] are mapped
/// by the front camera's orthographic projection into a square region, at [`FACE_CHART_DENSITY`] times
/// the texel density of the rest, which uvunwrap packs around it (the region is packed as a flat square
/// stand-in of that size, removed afterwards). Vertices on the chart's border are split like any seam
/// vertex. Without face triangles this is [`unwrap`] and no chart.
pub fn unwrap_with_face_chart(
    mesh: &Mesh,
    classes: &[u8],
    face_class: u8,
    opts: &AtlasOptions,
) -> Result<(Mesh, AtlasStats, Option<FaceChart>)> {
    opts.validate()?;
    if classes.len() != mesh.positions.len() {
        return Err(Error::internal(format!(
            "face chart: {} classes for {} vertices",
            classes.len(),
            mesh.positions.len()
        )));
    }
    let face = face_chart_triangles(mesh, classes, face_class);
    if face.is_empty() {
        let (m, st) = unwrap(mesh, opts)?;
        return Ok((m, st, None));
    }
    let t0 = std::time::Instant::now();
    let nt = mesh.n_triangles();
    let mut in_face = vec![false; nt];
    for &t in &face {
        in_face[t as usize] = true;
    }
    // The chart's front projection: (x, -y) of its vertices; its bounding square.
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for &t in &face {
        for k in 0..3 {
            let p = mesh.positions[mesh.indices[3 * t as usize + k] as usize];
            let q = [p[0], -p[1]];
            for a in 0..2 {
                lo[a] = lo[a].min(q[a]);
                hi[a] = hi[a].max(q[a]);
            }
        }
    }
    let side = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-6);
    // The rest, plus the stand-in square (two triangles, far from the mesh, side * density).
    let mut rest_of = vec![u32::MAX; mesh.positions.len()];
    let mut positions = Vec::new();
    let mut rest_index = Vec::new();
    let mut rest_tris = Vec::new();
    for t in (0..nt).filter(|&t| !in_face[t]) {
        for k in 0..3 {
            let v = mesh.indices[3 * t + k] as usize;
            if rest_of[v] == u32::MAX {
                rest_of[v] = positions.len() as u32;
                positions.push(mesh.positions[v]);
                rest_index.push(v as u32);
            }
            rest_tris.push(rest_of[v]);
        }
    }
    let n_rest_tris = rest_tris.len() / 3;
    let (blo, bhi) = mesh.bounds();
    let far = [bhi[0] + 10.0 * (1.0 + bhi[0] - blo[0]), blo[1], blo[2]];
    let l = side * FACE_CHART_DENSITY;
    let q0 = positions.len() as u32;
    for (dx, dy) in [(0.0, 0.0), (l, 0.0), (l, l), (0.0, l)] {
        positions.push([far[0] + dx, far[1] + dy, far[2]]);
    }
    rest_tris.extend([q0, q0 + 1, q0 + 2, q0, q0 + 2, q0 + 3]);
    let input = uvunwrap::MeshInput::new(&positions, &rest_tris);
    let atlas = uvunwrap::generate(&[input], &opts.uvunwrap()).map_err(|e| match e {
        uvunwrap::Error::InvalidOption { .. } => Error::invalid(format!("atlas: {e}")),
        _ => Error::internal(format!("atlas: {e}")),
    })?;
    let size = opts.texture_size;
    if atlas.page_count > 1 || atlas.width > size || atlas.height > size {
        return Err(Error::invalid(format!(
            "texture size {size}: the {} charts (the face's included) with {} texels of padding need {} \
             pages of {}x{} texels; give a larger texture size",
            atlas.chart_count, opts.padding_texels, atlas.page_count, atlas.width, atlas.height
        )));
    }
    let out_mesh = atlas
        .meshes
        .into_iter()
        .next()
        .ok_or_else(|| Error::internal("atlas: no output mesh"))?;
    let (sx, sy) = (
        atlas.width as f32 / size as f32,
        atlas.height as f32 / size as f32,
    );
    let to_uv = |uv: [f32; 2]| [(uv[0] * sx).clamp(0.0, 1.0), (uv[1] * sy).clamp(0.0, 1.0)];
    // The stand-in's square, then the rest's render vertices.
    let (mut rlo, mut rhi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for v in out_mesh.vertices.iter().filter(|v| v.xref >= q0) {
        let uv = to_uv(v.uv);
        for a in 0..2 {
            rlo[a] = rlo[a].min(uv[a]);
            rhi[a] = rhi[a].max(uv[a]);
        }
    }
    if !(rlo[0] <= rhi[0] && rlo[1] <= rhi[1]) {
        return Err(Error::internal(
            "atlas: the face chart's square was not packed",
        ));
    }
    let scale = ((rhi[0] - rlo[0]).min(rhi[1] - rlo[1])) / side;
    let chart = FaceChart {
        triangles: face.clone(),
        scale,
        offset: [rlo[0] - scale * lo[0], rlo[1] - scale * lo[1]],
        rect: [rlo[0], rlo[1], rlo[0] + side * scale, rlo[1] + side * scale],
    };
    let mut out = Mesh::default();
    let mut render_of = vec![u32::MAX; out_mesh.vertices.len()];
    for (i, v) in out_mesh.vertices.iter().enumerate() {
        if v.xref >= q0 {
            continue;
        }
        let w = rest_index[v.xref as usize] as usize;
        render_of[i] = out.positions.len() as u32;
        out.positions.push(mesh.positions[w]);
        out.normals.push(mesh.normals[w]);
        out.colors.push(mesh.colors[w]);
        out.uvs.push(to_uv(v.uv));
        out.weld.push(w as u32);
    }
    // The face chart's own render vertices.
    let mut face_of = vec![u32::MAX; mesh.positions.len()];
    for &t in &face {
        for k in 0..3 {
            let w = mesh.indices[3 * t as usize + k] as usize;
            if face_of[w] == u32::MAX {
                face_of[w] = out.positions.len() as u32;
                out.positions.push(mesh.positions[w]);
                out.normals.push(mesh.normals[w]);
                out.colors.push(mesh.colors[w]);
                out.uvs.push(chart.uv(mesh.positions[w]));
                out.weld.push(w as u32);
            }
        }
    }
    // Triangles in the input's order.
    let mut rest_t = 0usize;
    for t in 0..nt {
        if in_face[t] {
            for k in 0..3 {
                out.indices.push(face_of[mesh.indices[3 * t + k] as usize]);
            }
        } else {
            for k in 0..3 {
                let r = render_of[out_mesh.indices[3 * rest_t + k] as usize];
                if r == u32::MAX {
                    return Err(Error::internal("atlas: a triangle lost its vertex"));
                }
                out.indices.push(r);
            }
            rest_t += 1;
        }
    }
    debug_assert_eq!(rest_t, n_rest_tris);
    let covered: f32 = out
        .indices
        .chunks_exact(3)
        .map(|t| {
            let q = [0, 1, 2].map(|k| out.uvs[t[k] as usize]);
            ((q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]))
                .abs()
                / 2.0
        })
        .sum();
    let stats = AtlasStats {
        charts: atlas.chart_count as usize,
        utilisation: covered,
        pages: atlas.page_count,
        stretch: l2_stretch(&out),
        texels_per_unit: atlas.texels_per_unit,
        vertices_before: mesh.positions.len(),
        vertices_after: out.positions.len(),
        time_s: t0.elapsed().as_secs_f64(),
    };
    Ok((out, stats, Some(chart)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed UV sphere of `rings` x `segments` quads with poles as single vertices.
    fn sphere(rings: usize, segments: usize) -> Mesh {
        let mut m = Mesh::default();
        let mut push = |p: [f32; 3]| {
            m.positions.push(p);
            m.normals.push(p);
            m.colors.push([p[0].abs(), p[1].abs(), p[2].abs(), 1.0]);
        };
        push([0.0, 0.0, 1.0]);
        for r in 1..rings {
            let th = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..segments {
                let ph = 2.0 * std::f32::consts::PI * s as f32 / segments as f32;
                push([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()]);
            }
        }
        push([0.0, 0.0, -1.0]);
        let last = (m.positions.len() - 1) as u32;
        let id = |r: usize, s: usize| (1 + (r - 1) * segments + s % segments) as u32;
        for s in 0..segments {
            m.indices.extend([0, id(1, s), id(1, s + 1)]);
            m.indices
                .extend([last, id(rings - 1, s + 1), id(rings - 1, s)]);
        }
        for r in 1..rings - 1 {
            for s in 0..segments {
                let (a, b, c, d) = (id(r, s), id(r, s + 1), id(r + 1, s), id(r + 1, s + 1));
                m.indices.extend([a, c, b, b, c, d]);
            }
        }
        m
    }

    #[test]
    fn sphere_unwraps_with_seams_split_and_attributes_kept() {
        let m = sphere(16, 24);
        let opts = AtlasOptions {
            texture_size: 256,
            ..Default::default()
        };
        let (a, st) = unwrap(&m, &opts).unwrap();
        assert_eq!(a.indices.len(), m.indices.len());
        assert_eq!(a.uvs.len(), a.positions.len());
        assert_eq!(a.weld.len(), a.positions.len());
        assert!(st.charts >= 2, "a closed sphere needs a seam: {st:?}");
        assert_eq!(st.pages, 1);
        assert!(st.vertices_after > st.vertices_before, "{st:?}");
        assert!(st.utilisation > 0.3 && st.utilisation <= 1.0, "{st:?}");
        assert!(st.stretch >= 1.0 && st.stretch < 1.2, "{st:?}");
        for (i, &w) in a.weld.iter().enumerate() {
            let w = w as usize;
            assert_eq!(a.positions[i], m.positions[w]);
            assert_eq!(a.normals[i], m.normals[w]);
            assert_eq!(a.colors[i], m.colors[w]);
            assert!(a.uvs[i].iter().all(|x| (0.0..=1.0).contains(x)));
        }
        for (t, u) in a.indices.chunks_exact(3).zip(m.indices.chunks_exact(3)) {
            assert_eq!(
                [t[0], t[1], t[2]].map(|v| a.weld[v as usize]),
                [u[0], u[1], u[2]]
            );
        }
        // Every vertex keeps its padding from the page edges.
        let pad = opts.padding_texels as f32 / opts.texture_size as f32;
        for uv in &a.uvs {
            assert!(
                uv.iter().all(|&x| x >= pad * 0.99 && x <= 1.0 - pad * 0.99),
                "{uv:?}"
            );
        }
    }

    #[test]
    fn texture_sizes_are_checked_by_name() {
        for (s, what) in [
            (32, "out of range"),
            (102, "multiple of 4"),
            (8192, "out of range"),
        ] {
            let o = AtlasOptions {
                texture_size: s,
                ..Default::default()
            };
            let e = unwrap(&sphere(4, 6), &o).unwrap_err();
            assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
            let msg = e.to_string();
            assert!(msg.contains(&s.to_string()) && msg.contains(what), "{msg}");
        }
        for s in [64, 100, 4096] {
            let o = AtlasOptions {
                texture_size: s,
                ..Default::default()
            };
            assert!(o.validate().is_ok());
        }
    }

    #[test]
    fn charts_that_need_a_second_page_are_refused_by_name() {
        // 40 separate spheres: at least 80 charts, each with an 8-texel gutter, cannot share 64 x 64 texels.
        let mut m = Mesh::default();
        let s = sphere(4, 6);
        for k in 0..40 {
            let base = m.positions.len() as u32;
            let off = [3.0 * k as f32, 0.0, 0.0];
            m.positions
                .extend(s.positions.iter().map(|p| [p[0] + off[0], p[1], p[2]]));
            m.normals.extend(&s.normals);
            m.colors.extend(&s.colors);
            m.indices.extend(s.indices.iter().map(|&i| base + i));
        }
        let o = AtlasOptions {
            texture_size: 64,
            ..Default::default()
        };
        let e = unwrap(&m, &o).unwrap_err();
        assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
        assert!(e.to_string().contains("texture size 64"), "{e}");
        let o = AtlasOptions {
            texture_size: 1024,
            ..Default::default()
        };
        let (_, st) = unwrap(&m, &o).unwrap();
        assert!(st.charts >= 80 && st.pages == 1, "{st:?}");
    }

    #[test]
    fn an_empty_mesh_unwraps_to_itself() {
        let (a, st) = unwrap(&Mesh::default(), &AtlasOptions::default()).unwrap();
        assert_eq!(a, Mesh::default());
        assert_eq!(st.charts, 0);
    }

    #[test]
    fn stretch_of_an_isometry_is_one() {
        let m = Mesh {
            positions: vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]],
            uvs: vec![[0.1, 0.1], [0.3, 0.1], [0.1, 0.3]],
            indices: vec![0, 1, 2],
            ..Default::default()
        };
        assert!((l2_stretch(&m) - 1.0).abs() < 1e-5);
        let m = Mesh {
            uvs: vec![[0.1, 0.1], [0.5, 0.1], [0.1, 0.2]],
            ..m
        };
        assert!(l2_stretch(&m) > 1.1);
    }
}
