//! Texture bake per layer: base colour (RGBA8, sRGB) and a tangent-space normal map (RGBA8, linear) in the
//! layer's UV atlas, from the field, on the GPU.
//!
//! 1. `texture_bake` rasterises the triangles in UV space (texel centres, top-left rule) and `jump_flood`
//!    finds, for every uncovered texel, its nearest covered texel; texels within the gutter take that
//!    texel's triangle with their own barycentrics clamped to it, so a seam repeats its own chart's surface
//!    instead of bleeding the neighbour's.
//! 2. Every covered and gutter texel's interpolated point is moved onto the layer's zero level along the
//!    interpolated normal: secant steps on the layer's semantic-equivalent SDF (the field queried through
//!    [`DeviceField::record_points`]), each clamped to [`PROJECTION_VOXELS`] fine voxels from the
//!    simplified surface, keeping the point with the smallest |SDF|.
//! 3. There the field's colour gives the base colour and the SDF gradient (central differences, step
//!    [`GRADIENT_VOXELS`] voxels) the normal, expressed in the MikkTSpace tangent frame of the mesh (the
//!    `mikktspace` crate, the frame glTF and engines reconstruct from NORMAL + TANGENT).
//! 4. `push_pull` fills the texels no chart reaches from the mip pyramid of the filled ones.
//!
//! The base colour texture stores the field's colour sRGB-encoded: a linear field's colour (the reference
//! character) is encoded, an sRGB field's (the network's, [`ColourSpace::Srgb`]) is stored as it is.

use crate::field::{ColourSpace, DeviceField, FieldSample, Layer};
use crate::gpu::{Buffer, Gpu};
use crate::kernels::cpu::layer_sdf::{argmax, equivalent_sdf, restore_class};
use crate::kernels::cpu::texture_bake::{Texel, NONE};
use crate::kernels::{jump_flood, push_pull, texture_bake};
use crate::mesh::Mesh;
use crate::{Error, Result};

/// Smallest texture edge of the bake, in texels.
pub const MIN_TEXTURE_SIZE: u32 = 16;
/// Largest texture edge of the bake, in texels.
pub const MAX_TEXTURE_SIZE: u32 = 4096;
/// The default texture edge.
pub const DEFAULT_TEXTURE_SIZE: u32 = 1024;
/// The default gutter, in texels.
pub const DEFAULT_GUTTER: u32 = 8;
/// Smallest gutter, in texels (a box-filtered mip 2 levels down still sees only the chart's own colours).
pub const MIN_GUTTER: u32 = 4;
/// Largest distance the projection moves a point from the simplified surface, in fine voxels.
pub const PROJECTION_VOXELS: f32 = 2.0;
/// Step of the central differences for the normal map, in fine voxels.
pub const GRADIENT_VOXELS: f32 = 0.5;
/// Secant evaluations per texel after the first.
const SECANT_STEPS: usize = 3;
/// Texels per resolve dispatch (48 bytes each).
const BAND_TEXELS: u64 = 1 << 18;
/// Points per field evaluation.
const EVAL_POINTS: usize = 1 << 16;

/// What to bake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TextureOptions {
    /// Edge of the square textures, in texels ([`MIN_TEXTURE_SIZE`]..=[`MAX_TEXTURE_SIZE`]).
    pub size: u32,
    /// Texels around each chart that repeat the chart's own surface ([`MIN_GUTTER`]..=64).
    pub gutter: u32,
}

impl Default for TextureOptions {
    fn default() -> Self {
        TextureOptions {
            size: DEFAULT_TEXTURE_SIZE,
            gutter: DEFAULT_GUTTER,
        }
    }
}

impl TextureOptions {
    /// Checks every value, naming the offending one.
    pub fn validate(&self) -> Result<()> {
        let s = self.size;
        if !(MIN_TEXTURE_SIZE..=MAX_TEXTURE_SIZE).contains(&s) {
            return Err(Error::invalid(format!(
                "texture size {s} is out of range ({MIN_TEXTURE_SIZE}..={MAX_TEXTURE_SIZE} texels)"
            )));
        }
        if !(MIN_GUTTER..=64).contains(&self.gutter) {
            return Err(Error::invalid(format!(
                "texture gutter of {} texels is out of range ({MIN_GUTTER}..=64)",
                self.gutter
            )));
        }
        Ok(())
    }

    /// The atlas the bake needs: the texture's edge (at least the atlas's smallest, a multiple of 4).
    pub fn atlas(&self) -> crate::mesh::atlas::AtlasOptions {
        crate::mesh::atlas::AtlasOptions {
            texture_size: self
                .size
                .max(crate::mesh::atlas::MIN_TEXTURE_SIZE)
                .next_multiple_of(4),
            ..Default::default()
        }
    }
}

/// An RGBA8 image, rows top to bottom (glTF's v), straight alpha.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// `width * height * 4` bytes.
    pub rgba: Vec<u8>,
}

/// What the bake of one layer measured.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BakeStats {
    /// Texels covered by a triangle.
    pub covered: usize,
    /// Gutter texels (the nearest chart's surface, clamped).
    pub gutter: usize,
    /// Texels filled by push-pull.
    pub filled: usize,
    /// Projected texels whose final |SDF| is under 1% of a voxel.
    pub converged: usize,
    /// Mean distance the projection moved a point, in voxels.
    pub mean_step_voxels: f32,
    /// Field evaluations.
    pub field_evals: u64,
    /// Triangle corners whose MikkTSpace tangent differs from the one their vertex keeps (see [`tangents`]).
    pub tangent_conflicts: usize,
    /// Covered and gutter texels whose colour came from the input views (back-projection).
    pub from_views: usize,
    /// Wall time in seconds.
    pub time_s: f64,
}

/// The textures of one layer.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerTextures {
    /// Base colour, sRGB-encoded, alpha 255.
    pub base_color: Image,
    /// Tangent-space normal map (x, y, z as `0.5 * v + 0.5` in r, g, b; linear), alpha 255.
    pub normal: Image,
    /// Per render vertex of the layer's mesh: the MikkTSpace tangent (xyz) and bitangent sign (w), glTF's
    /// `TANGENT` (bitangent = `cross(normal, tangent.xyz) * w`).
    pub tangents: Vec<[f32; 4]>,
    /// Per texel: 0 filled by push-pull, 1 covered, 2 gutter.
    pub coverage: Vec<u8>,
    /// Per texel: the field's class at the texel's sample (argmax; 255 where push-pull filled it).
    pub classes: Vec<u8>,
    /// What the bake measured.
    pub stats: BakeStats,
}

/// Output frame (glTF) back to the model frame the field is queried in: the inverse of
/// [`crate::mesh::model_to_output`].
pub fn output_to_model(p: [f32; 3]) -> [f32; 3] {
    [p[2], p[0], p[1]]
}

struct Mikk<'a> {
    mesh: &'a Mesh,
    tangents: Vec<[f32; 4]>,
    set: Vec<bool>,
    disagree: usize,
}

impl mikktspace::Geometry for Mikk<'_> {
    fn num_faces(&self) -> usize {
        self.mesh.indices.len() / 3
    }
    fn num_vertices_of_face(&self, _face: usize) -> usize {
        3
    }
    fn position(&self, face: usize, vert: usize) -> [f32; 3] {
        self.mesh.positions[self.mesh.indices[face * 3 + vert] as usize]
    }
    fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
        self.mesh.normals[self.mesh.indices[face * 3 + vert] as usize]
    }
    fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
        self.mesh.uvs[self.mesh.indices[face * 3 + vert] as usize]
    }
    fn set_tangent_encoded(&mut self, tangent: [f32; 4], face: usize, vert: usize) {
        let v = self.mesh.indices[face * 3 + vert] as usize;
        if self.set[v] {
            let o = self.tangents[v];
            let d = (0..3)
                .map(|a| (o[a] - tangent[a]).abs())
                .fold(0.0, f32::max);
            if d > 1e-3 || o[3] != tangent[3] {
                self.disagree += 1;
            }
        } else {
            self.tangents[v] = tangent;
            self.set[v] = true;
        }
    }
}

/// MikkTSpace tangents per render vertex of `mesh` (which has UVs). A vertex whose corners get different
/// tangents (rare: mirrored UVs meeting at a vertex the atlas did not split) keeps its first corner's, which
/// the bake then uses too, so the normal map and the engine still agree.
pub fn tangents(mesh: &Mesh) -> Result<Vec<[f32; 4]>> {
    tangents_counted(mesh).map(|(t, _)| t)
}

/// [`tangents`] and the number of corners whose own tangent was not kept.
fn tangents_counted(mesh: &Mesh) -> Result<(Vec<[f32; 4]>, usize)> {
    let n = mesh.positions.len();
    let mut m = Mikk {
        mesh,
        tangents: vec![[1.0, 0.0, 0.0, 1.0]; n],
        set: vec![false; n],
        disagree: 0,
    };
    if !mesh.indices.is_empty() && !mikktspace::generate_tangents(&mut m) {
        return Err(Error::internal("MikkTSpace failed on the layer's mesh"));
    }
    let conflicts = m.disagree;
    let t = m
        .tangents
        .into_iter()
        .map(|t| {
            let l = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
            if l.is_finite() && l > 1e-12 {
                [
                    t[0] / l,
                    t[1] / l,
                    t[2] / l,
                    if t[3] < 0.0 { -1.0 } else { 1.0 },
                ]
            } else {
                [1.0, 0.0, 0.0, 1.0]
            }
        })
        .collect();
    Ok((t, conflicts))
}

/// Evaluates the field at model-frame points on the GPU, in batches.
struct Evaluator<'f> {
    gpu: &'f Gpu,
    field: &'f dyn DeviceField,
    points: Buffer,
    samples: Buffer,
    evals: u64,
}

impl<'f> Evaluator<'f> {
    fn new(gpu: &'f Gpu, field: &'f dyn DeviceField) -> Result<Self> {
        Ok(Evaluator {
            gpu,
            field,
            points: gpu.buffer("bake points", EVAL_POINTS as u64 * 16)?,
            samples: gpu.buffer(
                "bake samples",
                EVAL_POINTS as u64 * std::mem::size_of::<FieldSample>() as u64,
            )?,
            evals: 0,
        })
    }

    fn eval(&mut self, points: &[[f32; 3]]) -> Result<Vec<FieldSample>> {
        let mut out = Vec::with_capacity(points.len());
        for chunk in points.chunks(EVAL_POINTS) {
            let p4: Vec<[f32; 4]> = chunk.iter().map(|p| [p[0], p[1], p[2], 1.0]).collect();
            self.points.write(0, &p4)?;
            let mut rec = self.gpu.record("bake field");
            self.field.record_points(
                &mut rec,
                self.points.all(),
                self.samples.all(),
                chunk.len() as u32,
            )?;
            rec.submit()?;
            out.extend(self.samples.read::<FieldSample>(0, chunk.len())?);
            self.evals += chunk.len() as u64;
        }
        Ok(out)
    }
}

/// The field's class (argmax of the semantic probabilities, lowest index on ties) at every vertex of
/// `mesh` (output frame), evaluated on the GPU in batches.
pub fn vertex_classes(gpu: &Gpu, field: &dyn DeviceField, mesh: &Mesh) -> Result<Vec<u8>> {
    if mesh.positions.is_empty() {
        return Ok(Vec::new());
    }
    let mut ev = Evaluator::new(gpu, field)?;
    let pts: Vec<[f32; 3]> = mesh.positions.iter().map(|&p| output_to_model(p)).collect();
    Ok(ev
        .eval(&pts)?
        .iter()
        .map(|s| argmax(&s.semantics) as u8)
        .collect())
}

fn add(a: [f32; 3], b: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f32; 3]) -> Option<[f32; 3]> {
    let l = dot(a, a).sqrt();
    (l.is_finite() && l > 1e-20).then(|| [a[0] / l, a[1] / l, a[2] / l])
}

/// Rasterises `mesh`'s UVs and resolves every texel (covered, gutter or empty), on the GPU.
pub fn rasterise(gpu: &Gpu, mesh: &Mesh, size: [u32; 2], gutter: u32) -> Result<Vec<Texel>> {
    let texels = u64::from(size[0]) * u64::from(size[1]);
    let verts = gpu.buffer_from(
        "bake verts",
        &texture_bake::pack_vertices(&mesh.positions, &mesh.normals, &mesh.uvs),
    )?;
    let indices = gpu.buffer_from("bake indices", &mesh.indices)?;
    let ids = gpu.buffer("bake ids", texels * 4)?;
    let a = gpu.buffer("bake seeds a", texels * 4)?;
    let b = gpu.buffer("bake seeds b", texels * 4)?;
    let mut rec = gpu.record("texture_bake");
    rec.fill(&ids, NONE);
    let n_tris = (mesh.indices.len() / 3) as u32;
    texture_bake::record_cover(&mut rec, size, &verts, &indices, &ids, 0, n_tris)?;
    let seeds = jump_flood::record_flood(&mut rec, size, gutter, &ids, &a, &b)?;
    rec.submit()?;
    let band = BAND_TEXELS.min(texels);
    let out = gpu.buffer("bake texels", band * texture_bake::TEXEL_BYTES)?;
    let mut all = Vec::with_capacity(texels as usize);
    let mut base = 0u64;
    while base < texels {
        let n = band.min(texels - base);
        let mut rec = gpu.record("texture_bake resolve");
        texture_bake::record_resolve(
            &mut rec,
            size,
            gutter,
            &verts,
            &indices,
            &ids,
            seeds,
            &out,
            base as u32,
            n as u32,
        )?;
        rec.submit()?;
        let words: Vec<[f32; 4]> = out.read(0, n as usize * 3)?;
        all.extend(words.chunks(3).map(Texel::from_words));
        base += n;
    }
    Ok(all)
}

/// Fills the empty texels (alpha 0) of a packed RGBA8 image with push-pull on the GPU; alpha becomes 255.
pub fn fill(gpu: &Gpu, image: &[u32], size: [u32; 2]) -> Result<Vec<u8>> {
    let levels = gpu.buffer("bake pyramid", push_pull::pyramid_texels(size) * 4)?;
    levels.write(0, image)?;
    let mut rec = gpu.record("push_pull");
    push_pull::record_fill(&mut rec, size, &levels)?;
    rec.submit()?;
    let out: Vec<u32> = levels.read(0, image.len())?;
    Ok(out
        .iter()
        .flat_map(|&c| {
            let b = c.to_le_bytes();
            [b[0], b[1], b[2], 255]
        })
        .collect())
}

/// Bakes `layer`'s textures for `mesh` (output frame, with UVs from the atlas) from `field`, whose colour
/// is in `colour`; `voxel` is the fine grid's voxel edge (model units).
pub fn bake_layer(
    gpu: &Gpu,
    field: &dyn DeviceField,
    colour: ColourSpace,
    layer: Layer,
    mesh: &Mesh,
    voxel: f32,
    opts: &TextureOptions,
) -> Result<LayerTextures> {
    bake_layer_with_views(gpu, field, colour, layer, mesh, voxel, opts, None)
}

/// [`bake_layer`], with the base colour taken from the input `views` where they see the surface
/// ([`super::backproject`]; their depth buffers must hold every layer's mesh; the `u8` is the bit mask of
/// the meshes whose surface may be this layer's, see [`super::backproject::Views::colour`]).
#[allow(clippy::too_many_arguments)]
pub fn bake_layer_with_views(
    gpu: &Gpu,
    field: &dyn DeviceField,
    colour: ColourSpace,
    layer: Layer,
    mesh: &Mesh,
    voxel: f32,
    opts: &TextureOptions,
    views: Option<(&super::backproject::Views, u8)>,
) -> Result<LayerTextures> {
    opts.validate()?;
    let t0 = std::time::Instant::now();
    if mesh.uvs.len() != mesh.positions.len() || mesh.normals.len() != mesh.positions.len() {
        return Err(Error::internal(format!(
            "layer '{}': the bake needs UVs and normals for every vertex ({} positions, {} uvs, {} normals)",
            layer.name(),
            mesh.positions.len(),
            mesh.uvs.len(),
            mesh.normals.len()
        )));
    }
    let size = [opts.size, opts.size];
    let n_texels = (opts.size * opts.size) as usize;
    let (tangents, tangent_conflicts) = tangents_counted(mesh)?;
    let texels = if mesh.indices.is_empty() {
        vec![Texel::default(); n_texels]
    } else {
        rasterise(gpu, mesh, size, opts.gutter)?
    };
    let live: Vec<usize> = (0..n_texels).filter(|&k| texels[k].kind != 0).collect();
    let level = layer.level();
    // The layer's SDF as the extraction sees it: the semantic-equivalent SDF, with the raw SDF restored
    // where the layer's own class wins for the levels that restore it (cloth, hair; the extraction also
    // dilates that mask by one grid vertex, which a point query cannot).
    let restore = restore_class(level);
    let lsdf = |s: &FieldSample| {
        if restore.is_some_and(|c| argmax(&s.semantics) == c) {
            s.sdf
        } else {
            equivalent_sdf(level, s.sdf, &s.semantics)
        }
    };
    let mut ev = Evaluator::new(gpu, field)?;

    // Projection along the interpolated normal (model frame), secant steps clamped to the bound.
    let bound = PROJECTION_VOXELS * voxel;
    let origin: Vec<[f32; 3]> = live
        .iter()
        .map(|&k| output_to_model(texels[k].point))
        .collect();
    let dir: Vec<[f32; 3]> = live
        .iter()
        .map(|&k| output_to_model(texels[k].normal))
        .collect();
    let at = |i: usize, t: f32| add(origin[i], dir[i], t);
    let d0: Vec<f32> = ev.eval(&origin)?.iter().map(lsdf).collect();
    let mut prev: Vec<(f32, f32)> = d0.iter().map(|&d| (0.0, d)).collect();
    let mut best = prev.clone();
    let mut cur: Vec<f32> = d0.iter().map(|&d| (-d).clamp(-bound, bound)).collect();
    for step in 0..SECANT_STEPS {
        let pts: Vec<[f32; 3]> = (0..live.len()).map(|i| at(i, cur[i])).collect();
        let d: Vec<f32> = ev.eval(&pts)?.iter().map(lsdf).collect();
        for i in 0..live.len() {
            let (t, di) = (cur[i], d[i]);
            if di.abs() < best[i].1.abs() || !best[i].1.is_finite() {
                best[i] = (t, di);
            }
            if step + 1 < SECANT_STEPS {
                let (tp, dp) = prev[i];
                let next = if (di - dp).abs() > 1e-12 {
                    t - di * (t - tp) / (di - dp)
                } else {
                    t - di
                };
                prev[i] = (t, di);
                cur[i] = if next.is_finite() {
                    next.clamp(-bound, bound)
                } else {
                    t
                };
            }
        }
    }
    // Colour at the projected point, SDF gradient by central differences around it.
    let h = GRADIENT_VOXELS * voxel;
    let stencil = |out: &mut Vec<[f32; 3]>, p: [f32; 3]| {
        out.push(p);
        for a in 0..3 {
            let mut e = [0.0; 3];
            e[a] = h;
            out.push(add(p, e, 1.0));
            out.push(add(p, e, -1.0));
        }
    };
    let mut pts = Vec::with_capacity(live.len() * 7);
    for (i, b) in best.iter().enumerate() {
        stencil(&mut pts, at(i, b.0));
    }
    let mut s = ev.eval(&pts)?;
    // A projected point where another class wins has left the layer (a point query's layer SDF lacks the
    // extraction's dilated restore, so near a boundary between layers its nearest zero can be the
    // neighbour's wall, and the colour there the neighbour's): such texels keep the simplified surface.
    // Likewise a point whose SDF gradient turns more than 60 degrees from the interpolated normal has
    // reached another wall (the inside of a thin shell, a neighbouring part).
    let grad = |s: &[FieldSample]| [0, 1, 2].map(|a| lsdf(&s[1 + 2 * a]) - lsdf(&s[2 + 2 * a]));
    let left: Vec<usize> = (0..live.len())
        .filter(|&i| {
            let c = &s[i * 7..i * 7 + 7];
            let turned = normalize(grad(c)).is_none_or(|g| dot(g, dir[i]) < 0.5);
            best[i].0 != 0.0 && (turned || !layer.keeps(argmax(&c[0].semantics)))
        })
        .collect();
    if !left.is_empty() {
        let mut again = Vec::with_capacity(left.len() * 7);
        for &i in &left {
            best[i] = (0.0, d0[i]);
            stencil(&mut again, origin[i]);
        }
        let r = ev.eval(&again)?;
        for (j, &i) in left.iter().enumerate() {
            s[i * 7..i * 7 + 7].copy_from_slice(&r[j * 7..j * 7 + 7]);
        }
    }
    let converged = best.iter().filter(|b| b.1.abs() < 0.01 * voxel).count();
    let mean_step = if live.is_empty() {
        0.0
    } else {
        best.iter().map(|b| b.0.abs()).sum::<f32>() / live.len() as f32 / voxel
    };
    let mut color = vec![0u32; n_texels];
    let mut normal = vec![0u32; n_texels];
    let mut coverage = vec![0u8; n_texels];
    let mut classes = vec![255u8; n_texels];
    let pack = |c: [u8; 3]| u32::from_le_bytes([c[0], c[1], c[2], 255]);
    let mut from_views = 0;
    for (i, &k) in live.iter().enumerate() {
        let tx = &texels[k];
        coverage[k] = tx.kind as u8;
        let c = &s[i * 7];
        classes[k] = argmax(&c.semantics) as u8;
        let field_rgb = c.rgb.map(|v| colour.to_srgb8(v));
        // Only where the field's class at the point is the layer's own: a body point under tight cloth can
        // be the nearest mesh in a view whose picture shows the cloth.
        let own = layer.keeps(classes[k] as usize);
        let seen = views.filter(|_| own).and_then(|(v, accept)| {
            let f = field_rgb.map(|b| f32::from(b) / 255.0);
            v.colour(at(i, best[i].0), dir[i], accept, f, voxel)
        });
        color[k] = match seen {
            Some(rgb) => {
                from_views += 1;
                pack(rgb.map(|x| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
            }
            None => pack(field_rgb),
        };
        let g_model = [0, 1, 2]
            .map(|a| (lsdf(&s[i * 7 + 1 + 2 * a]) - lsdf(&s[i * 7 + 2 + 2 * a])) / (2.0 * h));
        let n = tx.normal;
        let g = normalize(crate::mesh::model_to_output(g_model)).unwrap_or(n);
        // The tangent frame an engine interpolates: the triangle's vertex tangents at the barycentrics,
        // made orthogonal to the interpolated normal.
        let tri = tx.tri as usize;
        let v = [0, 1, 2].map(|c| mesh.indices[tri * 3 + c] as usize);
        let mut t = [0f32; 3];
        for c in 0..3 {
            t = add(
                t,
                [tangents[v[c]][0], tangents[v[c]][1], tangents[v[c]][2]],
                tx.bary[c],
            );
        }
        let w = tangents[v[0]][3];
        let ts = match normalize(add(t, n, -dot(t, n))) {
            Some(t) => {
                let b = cross(n, t).map(|x| x * w);
                [dot(g, t), dot(g, b), dot(g, n)]
            }
            None => [0.0, 0.0, 1.0],
        };
        normal[k] = pack(ts.map(|x| ((x.clamp(-1.0, 1.0) * 0.5 + 0.5) * 255.0 + 0.5) as u8));
    }
    let base_color = fill(gpu, &color, size)?;
    let normal_map = fill(gpu, &normal, size)?;
    let covered = texels.iter().filter(|t| t.kind == 1).count();
    let stats = BakeStats {
        covered,
        gutter: live.len() - covered,
        filled: n_texels - live.len(),
        converged,
        mean_step_voxels: mean_step,
        field_evals: ev.evals,
        tangent_conflicts,
        from_views,
        time_s: t0.elapsed().as_secs_f64(),
    };
    Ok(LayerTextures {
        base_color: Image {
            width: opts.size,
            height: opts.size,
            rgba: base_color,
        },
        normal: Image {
            width: opts.size,
            height: opts.size,
            rgba: normal_map,
        },
        tangents,
        coverage,
        classes,
        stats,
    })
}
