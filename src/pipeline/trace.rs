//! `stdgen trace`: run the model on an input file and write every intermediate under the names the
//! reference run uses (`golden/slrm_tiny/case.safetensors`), so a run can be diffed against any reference.

use crate::extract::{extract, ExtractOptions};
use crate::field::{Field, FieldSample, N_CUBE_WEIGHTS};
use crate::field::{GridSpec, Layer};
use crate::gpu::Gpu;
use crate::nn::model::Model;
use crate::nn::{Branch, Trace};
use crate::{Error, Result};
use safetensors::{Dtype, SafeTensors};
use std::path::Path;

/// Points per field submission.
const BATCH: usize = 1 << 16;

/// Evaluates `field` on the GPU at `points` (model frame).
pub fn eval_points(gpu: &Gpu, field: &dyn Field, points: &[[f32; 3]]) -> Result<Vec<FieldSample>> {
    let dev = field.device(gpu)?;
    let n = points.len().clamp(1, BATCH);
    let pbuf = gpu.buffer("trace points", n as u64 * 16)?;
    let sbuf = gpu.buffer("trace samples", n as u64 * 48)?;
    let mut out = Vec::with_capacity(points.len());
    for chunk in points.chunks(BATCH) {
        let p4: Vec<[f32; 4]> = chunk.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
        pbuf.write(0, &p4)?;
        let mut rec = gpu.record("trace points");
        dev.record_points(&mut rec, pbuf.all(), sbuf.all(), chunk.len() as u32)?;
        rec.submit()?;
        out.extend(sbuf.read::<FieldSample>(0, chunk.len())?);
    }
    Ok(out)
}

/// Raw FlexiCubes weights of every cube of `grid` from `field` on the GPU.
pub fn all_cube_weights(
    gpu: &Gpu,
    field: &dyn Field,
    grid: &GridSpec,
) -> Result<Vec<[f32; N_CUBE_WEIGHTS]>> {
    let dev = field.device(gpu)?;
    let n = grid.n_cubes() as usize;
    let ids: Vec<u32> = (0..n as u32).collect();
    let mut out = Vec::with_capacity(n);
    let cap = n.clamp(1, BATCH);
    let cbuf = gpu.buffer("trace cubes", cap as u64 * 4)?;
    let wbuf = gpu.buffer("trace weights", (cap * N_CUBE_WEIGHTS) as u64 * 4)?;
    for chunk in ids.chunks(BATCH) {
        cbuf.write(0, chunk)?;
        let mut rec = gpu.record("trace cube weights");
        dev.record_cube_weights(&mut rec, grid, cbuf.all(), &wbuf, chunk.len() as u32)?;
        rec.submit()?;
        out.extend(wbuf.read::<[f32; N_CUBE_WEIGHTS]>(0, chunk.len())?);
    }
    Ok(out)
}

fn tensor_f32(st: &SafeTensors<'_>, name: &str) -> Result<Option<(Vec<usize>, Vec<f32>)>> {
    let t = match st.tensor(name) {
        Ok(t) => t,
        Err(_) => return Ok(None),
    };
    if t.dtype() != Dtype::F32 {
        return Err(Error::format(format!(
            "input tensor '{name}' is {:?}, expected F32",
            t.dtype()
        )));
    }
    let data = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(Some((t.shape().to_vec(), data)))
}

/// An output tensor: name, dtype, shape and little-endian bytes.
struct Out(String, Dtype, Vec<usize>, Vec<u8>);

fn f32_out(name: impl Into<String>, shape: &[usize], data: &[f32]) -> Out {
    Out(
        name.into(),
        Dtype::F32,
        shape.to_vec(),
        bytemuck::cast_slice(data).to_vec(),
    )
}

/// Runs `model` on the `images` and `cameras` tensors of `input` (and `points`, if present), on `grid`,
/// and writes the intermediates to `output` (atomically). Returns the names written.
pub fn trace(
    gpu: &Gpu,
    model: &Model,
    input: &Path,
    output: &Path,
    grid: GridSpec,
    branch: Branch,
) -> Result<Vec<String>> {
    let bytes = std::fs::read(input).map_err(|e| Error::io(input.display(), e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::format(format!("{}: not a safetensors file: {e}", input.display())))?;
    let (_, images) = tensor_f32(&st, "images")?.ok_or_else(|| {
        Error::format(format!(
            "{}: no 'images' tensor [1, 6, 3, S, S]",
            input.display()
        ))
    })?;
    let (_, cameras) = tensor_f32(&st, "cameras")?.ok_or_else(|| {
        Error::format(format!(
            "{}: no 'cameras' tensor [1, 6, 16]",
            input.display()
        ))
    })?;
    let points = tensor_f32(&st, "points")?;

    let mut tr = Trace::default();
    let planes = model.forward(&images, &cameras, branch, Some(&mut tr), &mut |_| true)?;
    let field = model.field(planes)?;
    let mut outs: Vec<Out> = Vec::new();
    let names: Vec<String> = tr.names().map(str::to_string).collect();
    for n in names {
        if let Some(t) = tr.take(&n) {
            outs.push(f32_out(n, &t.shape, &t.data));
        }
    }
    let split = |s: &[FieldSample], prefix: &str, n: usize, outs: &mut Vec<Out>| {
        let sdf: Vec<f32> = s.iter().map(|x| x.sdf).collect();
        let sem: Vec<f32> = s.iter().flat_map(|x| x.semantics).collect();
        let rgb: Vec<f32> = s.iter().flat_map(|x| x.rgb).collect();
        let def: Vec<f32> = s.iter().flat_map(|x| x.deformation).collect();
        let (sem_name, sdf_name) = if prefix == "points" {
            ("points_semantic", "points_sdf")
        } else {
            ("grid_semantics", "grid_sdf_raw")
        };
        outs.push(f32_out(sdf_name, &[1, n, 1], &sdf));
        outs.push(f32_out(sem_name, &[1, n, 4], &sem));
        outs.push(f32_out(format!("{prefix}_rgb"), &[1, n, 3], &rgb));
        outs.push(f32_out(format!("{prefix}_deformation"), &[1, n, 3], &def));
    };
    if let Some((_, p)) = points {
        let pts: Vec<[f32; 3]> = p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let s = eval_points(gpu, &field, &pts)?;
        split(&s, "points", pts.len(), &mut outs);
    }
    grid.validate()?;
    let verts: Vec<[f32; 3]> = (0..grid.n_vertices())
        .map(|v| grid.vertex_position(grid.vertex_coord(v)))
        .collect();
    let gs = eval_points(gpu, &field, &verts)?;
    split(&gs, "grid", verts.len(), &mut outs);
    let vpos: Vec<f32> = verts.iter().flatten().copied().collect();
    outs.push(f32_out("grid_verts", &[verts.len(), 3], &vpos));
    let w = all_cube_weights(gpu, &field, &grid)?;
    outs.push(f32_out(
        "grid_weight",
        &[1, w.len(), N_CUBE_WEIGHTS],
        &w.concat(),
    ));

    let mut opts = ExtractOptions::new(grid);
    opts.layers = Layer::ALL.to_vec();
    opts.coarse_to_fine = false;
    opts.reference_empty_fix = true;
    let ex = extract(gpu, &field, &opts, &mut |_, _| true)?;
    for l in &ex.layers {
        let lv = l.layer.level();
        let v: Vec<f32> = l.mesh.positions.iter().flatten().copied().collect();
        outs.push(f32_out(
            format!("flexi_level{lv}_mesh_vertices"),
            &[l.mesh.positions.len(), 3],
            &v,
        ));
        let faces: Vec<i64> = l.mesh.indices.iter().map(|&i| i as i64).collect();
        outs.push(Out(
            format!("flexi_level{lv}_mesh_faces"),
            Dtype::I64,
            vec![faces.len() / 3, 3],
            bytemuck::cast_slice(&faces).to_vec(),
        ));
        outs.push(Out(
            format!("flexi_level{lv}_empty_fix_triggered"),
            Dtype::I32,
            vec![1],
            (l.empty as i32).to_le_bytes().to_vec(),
        ));
    }

    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = outs
        .iter()
        .map(|o| {
            safetensors::tensor::TensorView::new(o.1, o.2.clone(), &o.3)
                .map(|v| (o.0.clone(), v))
                .map_err(|e| Error::internal(format!("trace tensor '{}': {e}", o.0)))
        })
        .collect::<Result<_>>()?;
    let data = safetensors::serialize(views, None)
        .map_err(|e| Error::internal(format!("safetensors: {e}")))?;
    crate::io::write_atomic(output, &data)?;
    Ok(outs.into_iter().map(|o| o.0).collect())
}

/// Which diffusion pipeline `stdgen trace --stage` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiffusionStage {
    /// The multi-view pipeline (`golden/mv_tiny` names).
    Multiview,
    /// The canonicalization pipeline (`golden/canon_tiny` names).
    Canonicalize,
}

/// The sampler settings of a diffusion trace: the step count is the case's number of timesteps, guidance
/// and eta are given (the case does not record them).
pub struct DiffusionTraceOptions {
    /// Guidance scale.
    pub guidance: f32,
    /// DDIM eta.
    pub eta: f32,
}

/// Runs a diffusion pipeline (`model`: its folder) on a case's inputs and noise draws (`input`, a
/// safetensors file with the golden names: `cond_image`, `pipe_prompt_embeds`, `pipe_timesteps` and the
/// noises for the multi-view pipeline; `image`, `timesteps`, `init_noise` for canonicalization) and writes
/// every intermediate under the same names to `out`. `text_context` is the canonicalization reference
/// UNet's context `[2, tokens, D]`. Returns the written names; nothing is written on error.
pub fn trace_diffusion(
    gpu: &Gpu,
    stage: DiffusionStage,
    model: &Path,
    input: &Path,
    out: &Path,
    opts: &DiffusionTraceOptions,
    text_context: Option<Vec<f32>>,
) -> Result<Vec<String>> {
    use crate::nn::diffusion::{Draws, SamplerOptions};
    let case = crate::nn::weights::TensorFile::open(input)?;
    let layout = case.layout();
    let get = |name: &str| -> Result<(Vec<f32>, Vec<usize>)> {
        let shape = case.shape(name)?.to_vec();
        Ok((case.f32(name)?.into_owned(), shape))
    };
    let steps_key = match stage {
        DiffusionStage::Multiview => "pipe_timesteps",
        DiffusionStage::Canonicalize => "timesteps",
    };
    let steps = *case
        .shape(steps_key)
        .map_err(|_| {
            Error::invalid(format!(
                "{}: no {steps_key} (the case's timesteps give the step count)",
                input.display()
            ))
        })?
        .first()
        .unwrap_or(&0);
    let sampler = SamplerOptions {
        steps,
        guidance: opts.guidance,
        eta: opts.eta,
    };
    let lookup = |name: &str| -> Option<Vec<f32>> {
        layout
            .contains_key(name)
            .then(|| case.f32(name).ok().map(|c| c.into_owned()))
            .flatten()
    };
    let mut draws = Draws::Named(&lookup);
    let mut trace = Trace::default();
    let mut progress = |_: usize, _: usize| true;
    let image_shape = |name: &str, shape: &[usize]| -> Result<[usize; 4]> {
        shape.try_into().map_err(|_| {
            Error::invalid(format!(
                "{}: {name} is {shape:?}, expected [1, 3, H, W]",
                input.display()
            ))
        })
    };
    match stage {
        DiffusionStage::Multiview => {
            let pipe = crate::nn::diffusion::MultiviewPipeline::load(gpu, model)?;
            let (image, shape) = get("cond_image")?;
            let (prompts, _) = get("pipe_prompt_embeds")?;
            let levels: Vec<usize> = (0..crate::nn::diffusion::multiview::LEVEL_CLASSES)
                .filter(|l| layout.contains_key(&format!("pipe_level{l}_image_embeds_noise")))
                .collect();
            pipe.run(
                &image,
                image_shape("cond_image", &shape)?,
                Some(&prompts),
                &levels,
                &sampler,
                &mut draws,
                &mut progress,
                Some(&mut trace),
            )?;
        }
        DiffusionStage::Canonicalize => {
            let text = text_context.ok_or_else(|| {
                Error::invalid("canonicalization trace: no text context for the reference UNet")
            })?;
            let pipe =
                crate::nn::diffusion::CanonicalizePipeline::with_text_context(gpu, model, text)?;
            let (image, shape) = get("image")?;
            pipe.run(
                &image,
                image_shape("image", &shape)?,
                &sampler,
                &mut draws,
                &mut progress,
                Some(&mut trace),
            )?;
        }
    }
    gpu.check_validation()?;
    crate::nn::diffusion::clip::write_trace(out, &trace)?;
    Ok(trace.names().map(String::from).collect())
}
