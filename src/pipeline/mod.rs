//! The pipeline that joins the network and the extraction: a field (the analytic reference character, or
//! the network's triplanes from six views) in, a layered character out, meshes in the output frame.

pub mod backproject;
pub mod bake;
pub mod face;
pub mod picture;
pub mod trace;

use crate::extract::{self, ExtractOptions, ExtractStats, Progress};
use crate::field::grid::{GridSpec, MAX_RES};
use crate::field::Layer;
use crate::field::{ColourSpace, Field};
use crate::gpu::Gpu;
use crate::mesh::atlas::{self, AtlasOptions, AtlasStats};
use crate::mesh::clean::{remove_islands, CleanStats};
use crate::mesh::lod::{self, LodLevel, LodSeams};
use crate::mesh::simplify::{simplify, SimplifyStats};
use crate::mesh::{model_to_output, Mesh};
use crate::{Error, Result};
use std::path::Path;

/// The StdGEN++ grid, the default: 256 x 256 x 384 cubes over the 1.4 x 1.4 x 2.1 box.
pub const DEFAULT_GRID: [u32; 3] = [256, 256, 384];
/// The default device-memory budget: 4 GiB.
pub const DEFAULT_MEMORY_BUDGET: u64 = 4 << 30;

/// What to generate.
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    /// FlexiCubes grid resolution (x, y, z in the model frame: z is the character's height).
    pub grid: [u32; 3],
    /// Layers, in output order.
    pub layers: Vec<Layer>,
    /// Coarse-to-fine proposal (true) or dense evaluation of every grid vertex.
    pub coarse_to_fine: bool,
    /// Device-memory budget in bytes.
    pub memory_budget: u64,
    /// Clean-up: connected components whose bounding-box diagonal is below this many fine voxels, or that
    /// are enclosed in another component of their layer, are removed (0 keeps every component).
    pub min_island_voxels: f32,
    /// Triangles per layer after the clean-up ([`TriangleBudget::full`] keeps every triangle).
    pub triangles: TriangleBudget,
    /// A UV atlas per layer, made after the simplification (`None`, the default: no UVs). Needs a triangle
    /// budget for every layer: unwrapping a full-resolution layer takes minutes.
    pub atlas: Option<AtlasOptions>,
    /// Baked textures per layer (base colour and normal map, see [`bake`]; `None`, the default: vertex
    /// colours only). Needs an atlas: without [`GenerateOptions::atlas`] the bake's own
    /// ([`bake::TextureOptions::atlas`]) is made.
    pub textures: Option<bake::TextureOptions>,
    /// The face as one chart of the body layer's atlas, the front camera's projection (see
    /// [`atlas::unwrap_with_face_chart`]; default true; only with an atlas).
    pub face: bool,
    /// Extra levels of detail per layer, as fractions of LOD0's triangles (each in (0, 1), decreasing;
    /// see [`lod::build_lods`]). Empty, the default: LOD0 only (an engine that wants levels asks for
    /// them; they cost a simplification per level and are index buffers over LOD0's vertices).
    pub lods: Vec<f32>,
    /// How the levels treat UV seams ([`LodSeams::Slide`] by default).
    pub lod_seams: LodSeams,
}

/// The default clean-up threshold: components under 2 fine voxels across (sub-voxel bubbles, specks).
pub const DEFAULT_MIN_ISLAND_VOXELS: f32 = 2.0;

impl Default for GenerateOptions {
    fn default() -> Self {
        GenerateOptions {
            grid: DEFAULT_GRID,
            layers: Layer::DEFAULT.to_vec(),
            coarse_to_fine: true,
            memory_budget: DEFAULT_MEMORY_BUDGET,
            min_island_voxels: DEFAULT_MIN_ISLAND_VOXELS,
            triangles: TriangleBudget::full(),
            atlas: None,
            textures: None,
            face: true,
            lods: Vec::new(),
            lod_seams: LodSeams::default(),
        }
    }
}

/// A triangle budget per layer (0 keeps the layer's full mesh).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TriangleBudget {
    /// Triangles by layer level (0 whole ... 4 hair); 0 = every triangle.
    pub per_level: [usize; 5],
}

impl TriangleBudget {
    /// Every triangle of every layer.
    pub fn full() -> TriangleBudget {
        TriangleBudget::default()
    }

    /// Game-ready budgets: about 40k triangles for the body and the cloth, 25k for the hair, 80k for the
    /// holistic layers.
    pub fn game() -> TriangleBudget {
        TriangleBudget {
            per_level: [80_000, 80_000, 40_000, 40_000, 25_000],
        }
    }

    /// The budget of `layer` (0 = full).
    pub fn of(&self, layer: Layer) -> usize {
        self.per_level[layer.level() as usize]
    }

    /// Parses `full`, `game`, one count for every layer (`30000`) or per-layer counts
    /// (`body=40000,cloth=40000,hair=25000`, unnamed layers full); errors name the offending text.
    pub fn parse(s: &str) -> Result<TriangleBudget> {
        Self::parse_over(s, TriangleBudget::full())
    }

    /// As [`TriangleBudget::parse`], but layers a per-layer list leaves unnamed keep `base`'s budget (the
    /// CLI passes [`TriangleBudget::game`], its default, so `body=20000` changes only the body).
    pub fn parse_over(s: &str, base: TriangleBudget) -> Result<TriangleBudget> {
        let s = s.trim();
        match s {
            "full" | "0" => return Ok(TriangleBudget::full()),
            "game" => return Ok(TriangleBudget::game()),
            _ => {}
        }
        let count = |t: &str| {
            t.trim().parse::<usize>().map_err(|_| {
                Error::invalid(format!(
                    "triangle budget '{s}': '{t}' is not a non-negative integer (give full, game, N or layer=N,...)"
                ))
            })
        };
        if !s.contains('=') {
            let n = count(s)?;
            return Ok(TriangleBudget { per_level: [n; 5] });
        }
        let mut b = base;
        for part in s.split(',') {
            let (name, n) = part.split_once('=').ok_or_else(|| {
                Error::invalid(format!("triangle budget '{s}': '{part}' is not layer=N"))
            })?;
            let layer = parse_layers(name)?;
            b.per_level[layer[0].level() as usize] = count(n)?;
        }
        Ok(b)
    }
}

impl GenerateOptions {
    /// Checks every value, naming the offending one.
    pub fn validate(&self) -> Result<()> {
        for (axis, &r) in ["x", "y", "z"].iter().zip(&self.grid) {
            if !(2..=MAX_RES).contains(&r) {
                return Err(Error::invalid(format!(
                    "grid {}x{}x{}: {axis} = {r} is out of range (2..={MAX_RES})",
                    self.grid[0], self.grid[1], self.grid[2]
                )));
            }
        }
        if self.layers.is_empty() {
            return Err(Error::invalid("no layers requested"));
        }
        for (i, l) in self.layers.iter().enumerate() {
            if self.layers[..i].contains(l) {
                return Err(Error::invalid(format!(
                    "layer '{}' requested twice",
                    l.name()
                )));
            }
        }
        if self.memory_budget == 0 {
            return Err(Error::invalid("memory budget of 0 bytes"));
        }
        if !(self.min_island_voxels.is_finite() && self.min_island_voxels >= 0.0) {
            return Err(Error::invalid(format!(
                "island threshold of {} voxels must be >= 0",
                self.min_island_voxels
            )));
        }
        for (level, &n) in self.triangles.per_level.iter().enumerate() {
            if n > 0 && n < 4 {
                return Err(Error::invalid(format!(
                    "triangle budget of {n} for layer '{}' is too small (0 keeps the full mesh; at least 4)",
                    Layer::ALL[level].name()
                )));
            }
        }
        if let Some(t) = &self.textures {
            t.validate()?;
        }
        lod::validate_ratios(&self.lods)?;
        if let Some(a) = &self.effective_atlas() {
            a.validate()?;
            for l in &self.layers {
                if self.triangles.of(*l) == 0 {
                    return Err(Error::invalid(format!(
                        "a UV atlas needs a triangle budget: layer '{}' has the full mesh (give --triangles game or N)",
                        l.name()
                    )));
                }
            }
        }
        Ok(())
    }

    /// The atlas made: [`GenerateOptions::atlas`], else the bake's when textures are asked for.
    pub fn effective_atlas(&self) -> Option<AtlasOptions> {
        self.atlas.or_else(|| self.textures.map(|t| t.atlas()))
    }

    fn extract_options(&self) -> ExtractOptions {
        let mut o = ExtractOptions::new(GridSpec::stdgen(self.grid));
        o.layers = self.layers.clone();
        o.coarse_to_fine = self.coarse_to_fine;
        o.memory_budget = self.memory_budget;
        o
    }
}

/// Parses a comma-separated layer list such as `body,cloth,hair`; errors name the unknown layer.
pub fn parse_layers(s: &str) -> Result<Vec<Layer>> {
    let mut out = Vec::new();
    for name in s.split(',').map(str::trim) {
        let l = Layer::from_name(name).ok_or_else(|| {
            Error::invalid(format!(
                "unknown layer '{name}' (known: {})",
                Layer::ALL
                    .iter()
                    .map(|l| l.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        out.push(l);
    }
    Ok(out)
}

/// Parses `XxYxZ` (e.g. `256x256x384`); errors name the offending text.
pub fn parse_grid(s: &str) -> Result<[u32; 3]> {
    let parts: Vec<&str> = s.split(['x', 'X']).collect();
    if parts.len() != 3 {
        return Err(Error::invalid(format!(
            "grid '{s}' is not of the form XxYxZ"
        )));
    }
    let mut g = [0u32; 3];
    for (i, p) in parts.iter().enumerate() {
        g[i] = p.trim().parse::<u32>().map_err(|_| {
            Error::invalid(format!("grid '{s}': '{p}' is not a non-negative integer"))
        })?;
    }
    Ok(g)
}

/// One layer of a generated character.
#[derive(Debug, Clone)]
pub struct CharacterLayer {
    /// Which layer.
    pub layer: Layer,
    /// The mesh in the output frame (glTF: +Y up, facing +Z, CCW front faces).
    pub mesh: Mesh,
    /// Axis-aligned bounds of `mesh`.
    pub bounds: ([f32; 3], [f32; 3]),
    /// Whether the field had nothing of this layer (the mesh is then empty).
    pub empty: bool,
    /// What the clean-up removed.
    pub clean: CleanStats,
    /// What the simplification did (triangles before and after, error).
    pub simplified: SimplifyStats,
    /// What the UV atlas did (`None` without one).
    pub atlas: Option<AtlasStats>,
    /// Baked textures (`None` without [`GenerateOptions::textures`]).
    pub textures: Option<bake::LayerTextures>,
    /// Per render vertex of `mesh`: the field's class there (argmax of the semantic probabilities at the
    /// simplified vertex; 0 hair, 1 face skin, 2 body skin, 3 cloth).
    pub classes: Vec<u8>,
    /// The body layer's face chart (`None` for other layers, without an atlas or [`GenerateOptions::face`],
    /// or where no front-facing face skin was found).
    pub face_chart: Option<atlas::FaceChart>,
    /// Extra levels of detail (LOD1, LOD2, ...; empty without [`GenerateOptions::lods`]): index buffers
    /// over `mesh`'s vertices, so its UVs, tangents and textures serve every level.
    pub lods: Vec<LodLevel>,
}

/// A generated layered character.
#[derive(Debug, Clone)]
pub struct Character {
    /// The layers, in the requested order.
    pub layers: Vec<CharacterLayer>,
    /// What the extraction did and how long it took.
    pub stats: ExtractStats,
    /// How the meshes' vertex colours are encoded: the field's colour space (the GLB linearises sRGB ones
    /// for `COLOR_0`, which glTF defines as linear).
    pub colour_space: ColourSpace,
    /// The face layers from the body layer's face chart (`None` without a baked body layer with a face
    /// chart, see [`GenerateOptions::face`]; otherwise the layers or why there are none).
    pub face: Option<face::FaceResult>,
}

impl Character {
    /// The layer `layer`, if it was requested.
    pub fn layer(&self, layer: Layer) -> Option<&CharacterLayer> {
        self.layers.iter().find(|l| l.layer == layer)
    }
}

/// Converts a model-frame mesh to the output frame.
pub fn to_output_frame(mut mesh: Mesh) -> Mesh {
    for p in &mut mesh.positions {
        *p = model_to_output(*p);
    }
    for n in &mut mesh.normals {
        *n = model_to_output(*n);
    }
    mesh
}

/// Generates a layered character from `field`.
pub fn generate(
    gpu: &Gpu,
    field: &dyn Field,
    opts: &GenerateOptions,
    progress: Progress<'_>,
) -> Result<Character> {
    generate_with_views(gpu, field, opts, None, progress)
}

/// [`generate`], with the base colour textures taken from the input `views` where they see the surface
/// ([`backproject`]; only with [`GenerateOptions::textures`]). The bake runs after every layer's mesh is
/// made, so each view's visibility holds all the layers.
pub fn generate_with_views(
    gpu: &Gpu,
    field: &dyn Field,
    opts: &GenerateOptions,
    mut views: Option<backproject::Views>,
    progress: Progress<'_>,
) -> Result<Character> {
    opts.validate()?;
    let eo = opts.extract_options();
    let ex = extract::extract(gpu, field, &eo, progress)?;
    let mut stats = ex.stats;
    // The fine grid's largest voxel edge, for the clean-up threshold.
    let voxel = (0..3)
        .map(|a| eo.grid.scale[a] / eo.grid.res[a] as f32)
        .fold(0.0f32, f32::max);
    let (mut clean_s, mut simplify_s, mut atlas_s, mut bake_s, mut lod_s) =
        (0.0, 0.0, 0.0, 0.0, 0.0);
    let atlas_opts = opts.effective_atlas();
    let dev_field = field.device(gpu)?;
    let colour = field.colour_space();
    let mut layers = Vec::with_capacity(ex.layers.len());
    for l in ex.layers {
        let t0 = std::time::Instant::now();
        let (mesh, clean) = if opts.min_island_voxels > 0.0 {
            remove_islands(&l.mesh, opts.min_island_voxels * voxel)
        } else {
            (l.mesh, CleanStats::default())
        };
        clean_s += t0.elapsed().as_secs_f64();
        let t0 = std::time::Instant::now();
        let target = opts.triangles.of(l.layer);
        let (mesh, simplified) = if target > 0 {
            simplify(&mesh, target)
        } else {
            let n = mesh.n_triangles();
            let st = SimplifyStats {
                triangles_before: n,
                triangles_after: n,
                error: 0.0,
            };
            (mesh, st)
        };
        simplify_s += t0.elapsed().as_secs_f64();
        let mesh = to_output_frame(mesh);
        let classes = bake::vertex_classes(gpu, dev_field.as_ref(), &mesh)?;
        let named = |e| match e {
            Error::InvalidArgument(m) => {
                Error::InvalidArgument(format!("layer '{}': {m}", l.layer.name()))
            }
            e => e,
        };
        let (mesh, atlas, face_chart) = match &atlas_opts {
            Some(a) if opts.face && l.layer == Layer::Body => {
                let (m, st, chart) = atlas::unwrap_with_face_chart(
                    &mesh,
                    &classes,
                    crate::field::CLASS_FACE as u8,
                    a,
                )
                .map_err(named)?;
                atlas_s += st.time_s;
                (m, Some(st), chart)
            }
            Some(a) => {
                let (m, st) = atlas::unwrap(&mesh, a).map_err(named)?;
                atlas_s += st.time_s;
                (m, Some(st), None)
            }
            None => (mesh, None, None),
        };
        let classes = if mesh.weld.is_empty() {
            classes
        } else {
            mesh.weld.iter().map(|&w| classes[w as usize]).collect()
        };
        let lods = lod::build_lods(&mesh, &opts.lods, opts.lod_seams).map_err(named)?;
        lod_s += lods.iter().map(|l| l.time_s).sum::<f64>();
        // Baked after every layer's mesh exists (back-projection's visibility needs them all).
        let textures = None;
        let bounds = mesh.bounds();
        layers.push(CharacterLayer {
            layer: l.layer,
            mesh,
            bounds,
            empty: l.empty,
            clean,
            simplified,
            atlas,
            textures,
            classes,
            face_chart,
            lods,
        });
    }
    if let Some(t) = &opts.textures {
        let mut backproject_s = 0.0;
        if let Some(v) = &mut views {
            let t0 = std::time::Instant::now();
            let meshes: Vec<&Mesh> = layers.iter().map(|l| &l.mesh).collect();
            v.set_depth(gpu, &meshes)?;
            backproject_s = t0.elapsed().as_secs_f64();
        }
        // The meshes whose surface may be layer k's: those sharing a class with it (the holistic layers'
        // surfaces are the parts'), as a bit mask over the depth buffers' mesh tags.
        let kinds: Vec<Layer> = layers.iter().map(|l| l.layer).collect();
        let accept = |k: usize| {
            (0..kinds.len()).fold(0u8, |m, j| {
                let shared =
                    (0..crate::field::N_CLASSES).any(|c| kinds[k].keeps(c) && kinds[j].keeps(c));
                if shared {
                    m | (1 << j)
                } else {
                    m
                }
            })
        };
        for (k, l) in layers.iter_mut().enumerate() {
            let tex = bake::bake_layer_with_views(
                gpu,
                dev_field.as_ref(),
                colour,
                l.layer,
                &l.mesh,
                voxel,
                t,
                views.as_ref().map(|v| (v, accept(k))),
            )?;
            bake_s += tex.stats.time_s;
            stats.field_evals += tex.stats.field_evals;
            l.textures = Some(tex);
        }
        if views.is_some() {
            stats.stages.push(extract::StageTime {
                name: "visibility",
                wall_s: backproject_s,
                gpu_s: 0.0,
            });
        }
    }
    let mut mesh_stages = vec![("clean-up", clean_s), ("simplify", simplify_s)];
    if atlas_opts.is_some() {
        mesh_stages.push(("atlas", atlas_s));
    }
    if opts.textures.is_some() {
        mesh_stages.push(("bake", bake_s));
    }
    if !opts.lods.is_empty() {
        mesh_stages.push(("lod", lod_s));
    }
    for (name, wall_s) in mesh_stages {
        stats.stages.push(extract::StageTime {
            name,
            wall_s,
            gpu_s: 0.0,
        });
    }
    let mut face_result = None;
    if let Some(l) = layers.iter_mut().find(|l| l.layer == Layer::Body) {
        if let (Some(chart), Some(tex)) = (&l.face_chart, &mut l.textures) {
            let t0 = std::time::Instant::now();
            let f = face::face_layers(&l.mesh, chart, tex)?;
            // The body shows the face without its eyes' iris, brows and lash lines: those are the
            // iris and brow/lash primitives now.
            face::merge_base_skin(&f, &mut tex.base_color);
            face_result = Some(f);
            stats.stages.push(extract::StageTime {
                name: "face",
                wall_s: t0.elapsed().as_secs_f64(),
                gpu_s: 0.0,
            });
        }
    }
    Ok(Character {
        layers,
        stats,
        colour_space: colour,
        face: face_result,
    })
}

/// Replaces `c`'s face layers with an external model's (the learned-model slot, see
/// [`crate::face::external`]): validates them against the face crop, recomputes the eye openings, iris
/// ellipses, gaze contract and face primitives, and merges the new base skin into the body's base colour
/// texture. On error `c` is unchanged; an error also when `c` has no face (no textures, no body layer,
/// face layers off).
pub fn set_face_layers(c: &mut Character, layers: &crate::face::ExternalLayers<'_>) -> Result<()> {
    let f = c.face.as_ref().ok_or_else(|| {
        Error::invalid(
            "the character has no face chart (it needs a body layer, textures and face layers on)",
        )
    })?;
    let body = c
        .layers
        .iter_mut()
        .find(|l| l.layer == Layer::Body)
        .ok_or_else(|| Error::internal("a face without a body layer"))?;
    let (Some(chart), Some(tex)) = (&body.face_chart, &mut body.textures) else {
        return Err(Error::internal(
            "a face without the body's face chart or textures",
        ));
    };
    let new = f.with_layers(&body.mesh, chart, layers)?;
    face::merge_base_skin(&new, &mut tex.base_color);
    c.face = Some(new);
    Ok(())
}

/// Loads S-LRM weights (safetensors written by `stdgen convert`) and, optionally, the StdGEN++ face adapter
/// (a safetensors holding LoRA tensors only; it gets its own merged copy of the transformer weights).
pub fn load_model(gpu: &Gpu, path: &Path, face: Option<&Path>) -> Result<crate::nn::model::Model> {
    let weights = crate::nn::weights::Weights::open(path)?;
    weights.check_layout(weights.config())?;
    let adapter = match face {
        None => None,
        Some(f) => {
            let shown = f.display();
            let cfg = weights.config();
            let a = match crate::nn::weights::Weights::open(f) {
                // An adapter with its own config must be one of this model: a different LoRA rank or
                // scale would merge with the wrong factor and silently give a wrong face.
                Ok(a) => {
                    let ac = a.config();
                    if ac.lora_rank != cfg.lora_rank || ac.lora_scale != cfg.lora_scale {
                        return Err(Error::WeightMismatch(format!(
                            "face adapter {shown}: LoRA rank {} / scale {} in its metadata, the model has rank {} / scale {}",
                            ac.lora_rank, ac.lora_scale, cfg.lora_rank, cfg.lora_scale
                        )));
                    }
                    if ac != cfg {
                        return Err(Error::WeightMismatch(format!(
                            "face adapter {shown}: the config in its metadata differs from the model's"
                        )));
                    }
                    a
                }
                // An adapter file written without metadata borrows the base model's configuration.
                Err(Error::Format(_)) | Err(Error::WeightMismatch(_)) => {
                    crate::nn::weights::Weights::open_with_config(f, cfg.clone())?
                }
                Err(e) => return Err(e),
            };
            a.check_adapter_layout(cfg).map_err(|e| {
                Error::WeightMismatch(format!("face adapter {shown}: {}", e.message()))
            })?;
            Some(a)
        }
    };
    crate::nn::model::Model::load(gpu, &weights, adapter.as_ref())
}

/// Reads six input views (PNG/JPEG) and prepares them for `model`: composited on white, resized to the
/// model's input size like the reference (antialiased bicubic), clamped to [0, 1]; `[6, 3, S, S]`.
pub fn read_views(paths: &[std::path::PathBuf], size: usize) -> Result<Vec<f32>> {
    check_view_count(paths.len())?;
    let mut out = Vec::with_capacity(paths.len() * 3 * size * size);
    for p in paths {
        out.extend(crate::nn::image::input_view_from_file(p, size)?);
    }
    Ok(out)
}

/// Refuses any number of views but the model's six, naming the count.
fn check_view_count(n: usize) -> Result<()> {
    if n != crate::nn::cameras::N_VIEWS {
        return Err(Error::invalid(format!(
            "{n} input views given; the model takes exactly {} (azimuth 0, 45, 90, 180, 270, 315)",
            crate::nn::cameras::N_VIEWS
        )));
    }
    Ok(())
}

/// The view files a caller named: none, one folder (its six views, see [`views_in_dir`]) or six image
/// paths, each of which must exist; errors name the missing path or the wrong count.
pub fn view_paths(args: &[std::path::PathBuf]) -> Result<Vec<std::path::PathBuf>> {
    if let [dir] = args {
        if dir.is_dir() {
            return views_in_dir(dir);
        }
    }
    for p in args {
        if !p.exists() {
            return Err(Error::io(
                p.display(),
                "does not exist (give a folder holding 0.png ... 5.png, or six image paths)",
            ));
        }
    }
    if !args.is_empty() {
        check_view_count(args.len())?;
    }
    Ok(args.to_vec())
}

/// The six views of a folder: files whose names start with the view index 0-5 (e.g. `0.png` ... `5.png`).
pub fn views_in_dir(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut found: Vec<Option<std::path::PathBuf>> = vec![None; crate::nn::cameras::N_VIEWS];
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir.display(), e))?;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let stem = name.split('.').next().unwrap_or("");
        if let Ok(i) = stem
            .trim_start_matches(|c: char| !c.is_ascii_digit())
            .parse::<usize>()
        {
            if i < found.len() && found[i].is_none() {
                found[i] = Some(e.path());
            }
        }
    }
    found
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            p.ok_or_else(|| {
                Error::invalid(format!(
                    "{}: no image for view {i} (expected {i}.png or {i}.jpg)",
                    dir.display()
                ))
            })
        })
        .collect()
}

/// Generates a layered character from six prepared views (`[6, 3, S, S]` in [0, 1], the order of the
/// built-in StdGEN cameras) with `model`: the network, then the layered extraction of its triplane field.
pub fn generate_from_views(
    gpu: &Gpu,
    model: &crate::nn::model::Model,
    views: &[f32],
    opts: &GenerateOptions,
    progress: Progress<'_>,
) -> Result<Character> {
    generate_from_views_with(gpu, model, views, opts, true, progress)
}

/// [`generate_from_views`]; with `back_projection` (and textures) the bake takes colour from the views where
/// they see the surface ([`backproject`]), without it from the field alone.
pub fn generate_from_views_with(
    gpu: &Gpu,
    model: &crate::nn::model::Model,
    views: &[f32],
    opts: &GenerateOptions,
    back_projection: bool,
    progress: Progress<'_>,
) -> Result<Character> {
    opts.validate()?;
    // Refuse what the extraction would refuse before spending the forward pass on it.
    extract::preflight(gpu, &opts.extract_options())?;
    let cameras = crate::nn::cameras::input_cameras_flat();
    let t0 = std::time::Instant::now();
    let mut fs = crate::nn::model::ForwardStats::default();
    let planes = model.forward_timed(
        views,
        &cameras,
        crate::nn::Branch::Main,
        None,
        &mut |f| progress(extract::Stage::Network, f),
        &mut fs,
    )?;
    let network_s = t0.elapsed().as_secs_f64();
    let field = model.field(planes)?;
    let seen = if back_projection && opts.textures.is_some() {
        Some(backproject::Views::from_prepared(views)?)
    } else {
        None
    };
    let mut c = generate_with_views(gpu, &field, opts, seen, progress)?;
    let gpu_s = fs
        .stages
        .iter()
        .map(|(_, t)| t.total_ns as f64 * 1e-9)
        .sum();
    for (_, t) in &fs.stages {
        c.stats.kernels.merge(t);
    }
    c.stats.stages.insert(
        0,
        extract::StageTime {
            name: "network",
            wall_s: network_s,
            gpu_s,
        },
    );
    Ok(c)
}

/// Generates the built-in analytic reference character (no model needed).
pub fn generate_reference(
    gpu: &Gpu,
    opts: &GenerateOptions,
    progress: Progress<'_>,
) -> Result<Character> {
    let field = crate::field::reference::ReferenceCharacter::default();
    generate(gpu, &field, opts, progress)
}
