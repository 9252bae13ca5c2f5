//! The S-LRM's field decoder on the GPU: `triplane_sample` at the query points, the five decoder MLPs
//! (`matmul`, ReLU between layers) and `decoder_out`, in sub-batches that keep every binding within the
//! device's limit. Both the device decoder and the host one implement
//! [`TriplaneDecoder`], so a [`TriplaneField`](crate::field::TriplaneField) can be made from either.
//!
//! CPU reference: the host [`Decoder`]'s methods in `nn/reference.rs`.

use crate::error::{Error, Result};
use crate::field::{
    DeviceField, FieldSample, GridSpec, TriplaneDecoder, N_CLASSES, N_CUBE_WEIGHTS,
};
use crate::gpu::{Budget, Buffer, BufferSlice, Gpu, Recorder, Tensor};
use crate::kernels::cpu::decoder_out::{
    HEADS, HEAD_DEFORMATION, HEAD_RGB, HEAD_SDF, HEAD_SEMANTIC,
};
use crate::kernels::matmul::{record_matmul_strided, MatmulLayout, Residual};
use crate::kernels::triplane_sample::triplane_sample_rows;
use crate::kernels::{decoder_out, field_points, Act};
use crate::nn::device::DevLinear;
use crate::nn::load::{Decoder, Mlp};
use std::sync::{Arc, OnceLock};

/// Points per sub-batch at most (64K points x 240 features = 63 MB of features at full size).
const SUB_BATCH: usize = 1 << 16;

/// One decoder MLP on the device.
struct DevMlp {
    layers: Vec<DevLinear>,
}

impl DevMlp {
    fn upload(gpu: &Gpu, b: &Arc<Budget>, name: &str, m: &Mlp, inp: usize) -> Result<Self> {
        let layers = m
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| DevLinear::upload(gpu, b, &format!("{name} layer {i}"), l))
            .collect::<Result<Vec<_>>>()?;
        let chained = layers.windows(2).all(|w| w[0].out == w[1].inp);
        if layers.first().map(|l| l.inp) != Some(inp) || !chained {
            return Err(Error::WeightMismatch(format!(
                "decoder {name}: layer widths do not chain from {inp} inputs"
            )));
        }
        Ok(DevMlp { layers })
    }

    fn hidden(&self) -> usize {
        self.layers
            .iter()
            .rev()
            .skip(1)
            .map(|l| l.out)
            .max()
            .unwrap_or(0)
    }

    /// Records the MLP on `m` rows of `x` (row stride = the input width); the last layer writes columns
    /// `col..` of `out` with row stride `ldy`. Hidden layers ping-pong between `hid`.
    #[allow(clippy::too_many_arguments)]
    fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        x: &'a Buffer,
        hid: &'a [Buffer; 2],
        out: &'a Buffer,
        ldy: usize,
        col: usize,
        m: usize,
    ) -> Result<()> {
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            let input = if i == 0 { x } else { &hid[(i - 1) % 2] };
            let (dst, act, ld, off) = if i == last {
                (out, Act::None, ldy, col)
            } else {
                (&hid[i % 2], Act::Relu, l.out, 0)
            };
            let layout = MatmulLayout {
                m,
                k: l.inp,
                n: l.out,
                ldx: l.inp,
                x_off: 0,
                ldy: ld,
                y_off: off,
                ldr: l.out,
                r_off: 0,
            };
            record_matmul_strided(
                rec,
                input,
                &l.w.buf,
                l.b.as_ref().map(|b| &b.buf),
                Residual::None,
                act,
                dst,
                &layout,
            )?;
        }
        Ok(())
    }
}

/// The five decoder MLPs on the device, plus the host copy the CPU methods use.
pub struct DeviceDecoder {
    host: Arc<Decoder>,
    sdf: DevMlp,
    rgb: DevMlp,
    deformation: DevMlp,
    semantic: DevMlp,
    weight: DevMlp,
}

impl DeviceDecoder {
    /// Uploads `host`'s MLPs.
    pub(crate) fn new(gpu: &Gpu, b: &Arc<Budget>, host: Arc<Decoder>) -> Result<Self> {
        let f = 3 * host.channels;
        Ok(DeviceDecoder {
            sdf: DevMlp::upload(gpu, b, "net_sdf", &host.sdf, f)?,
            rgb: DevMlp::upload(gpu, b, "net_rgb", &host.rgb, f)?,
            deformation: DevMlp::upload(gpu, b, "net_deformation", &host.deformation, f)?,
            semantic: DevMlp::upload(gpu, b, "semantic_net", &host.semantic, f)?,
            weight: DevMlp::upload(gpu, b, "net_weight", &host.weight, 8 * f)?,
            host,
        })
    }

    fn hidden(&self) -> usize {
        [
            &self.sdf,
            &self.rgb,
            &self.deformation,
            &self.semantic,
            &self.weight,
        ]
        .iter()
        .map(|m| m.hidden())
        .max()
        .unwrap_or(0)
    }
}

impl TriplaneDecoder for Decoder {
    fn channels(&self) -> usize {
        self.channels
    }

    fn res(&self) -> usize {
        self.res
    }

    fn eval_points_cpu(&self, planes: &[f32], points: &[[f32; 3]], out: &mut [FieldSample]) {
        Decoder::eval_points_cpu(self, planes, points, out)
    }

    fn cube_weights_cpu(
        &self,
        planes: &[f32],
        grid: &GridSpec,
        cubes: &[u32],
        out: &mut [[f32; N_CUBE_WEIGHTS]],
    ) {
        Decoder::cube_weights_cpu(self, planes, grid, cubes, out)
    }

    /// Uploads the MLPs for one extraction (about 1 MB at full size).
    fn bind<'f>(&'f self, gpu: &Gpu, planes: Arc<Tensor>) -> Result<Box<dyn DeviceField + 'f>> {
        let budget = Budget::new(u64::MAX);
        let dec = DeviceDecoder::new(gpu, &budget, Arc::new(self.clone()))?;
        Ok(Box::new(DeviceTriplane::new(
            gpu,
            Held::Owned(Box::new(dec)),
            planes,
        )?))
    }
}

impl TriplaneDecoder for DeviceDecoder {
    fn channels(&self) -> usize {
        self.host.channels
    }

    fn res(&self) -> usize {
        self.host.res
    }

    fn eval_points_cpu(&self, planes: &[f32], points: &[[f32; 3]], out: &mut [FieldSample]) {
        self.host.eval_points_cpu(planes, points, out)
    }

    fn cube_weights_cpu(
        &self,
        planes: &[f32],
        grid: &GridSpec,
        cubes: &[u32],
        out: &mut [[f32; N_CUBE_WEIGHTS]],
    ) {
        self.host.cube_weights_cpu(planes, grid, cubes, out)
    }

    /// Binds the resident MLPs; `gpu` must be the device they (and `planes`) live on.
    fn bind<'f>(&'f self, gpu: &Gpu, planes: Arc<Tensor>) -> Result<Box<dyn DeviceField + 'f>> {
        if !self.sdf.layers[0].w.buf.is_on(gpu) || !planes.buf.is_on(gpu) {
            return Err(Error::invalid(
                "triplane field: the decoder and the planes live on another device than the one asked",
            ));
        }
        Ok(Box::new(DeviceTriplane::new(
            gpu,
            Held::Borrowed(self),
            planes,
        )?))
    }
}

/// The decoder a [`DeviceTriplane`] runs: the model's resident one, or one uploaded for one extraction.
enum Held<'f> {
    Borrowed(&'f DeviceDecoder),
    Owned(Box<DeviceDecoder>),
}

impl std::ops::Deref for Held<'_> {
    type Target = DeviceDecoder;
    fn deref(&self) -> &DeviceDecoder {
        match self {
            Held::Borrowed(d) => d,
            Held::Owned(d) => d,
        }
    }
}

/// A decoder and planes bound for one extraction: scratch for one sub-batch of points.
struct DeviceTriplane<'f> {
    decoder: Held<'f>,
    planes: Arc<Tensor>,
    gpu: Gpu,
    /// Points per sub-batch (a multiple of 8, so a cube sub-batch is `rows / 8` cubes).
    rows: usize,
    xyz: Buffer,
    feats: Buffer,
    hid: [Buffer; 2],
    heads: Buffer,
    /// The axis table of the grid cube weights were asked for (one grid per extraction).
    axes: OnceLock<(GridSpec, Buffer)>,
}

impl<'f> DeviceTriplane<'f> {
    fn new(gpu: &Gpu, decoder: Held<'f>, planes: Arc<Tensor>) -> Result<Self> {
        let d = &*decoder;
        let (c, r) = (d.host.channels, d.host.res);
        if planes.shape != [3, c, r, r] {
            return Err(Error::invalid(format!(
                "triplane field: planes of shape {:?}, the decoder reads [3, {c}, {r}, {r}]",
                planes.shape
            )));
        }
        let f = 3 * c;
        let widest = f.max(d.hidden()).max(HEADS) as u64 * 4;
        let rows = (gpu.max_binding_bytes() / widest).min(SUB_BATCH as u64) as usize / 8 * 8;
        if rows == 0 {
            return Err(Error::OverBudget(format!(
                "triplane field: the device binds {} bytes, less than 8 rows of {widest}",
                gpu.max_binding_bytes()
            )));
        }
        let bytes = |w: usize| (rows * w * 4) as u64;
        let hidden = d.hidden().max(1);
        Ok(DeviceTriplane {
            gpu: gpu.clone(),
            rows,
            xyz: gpu.buffer("triplane points", bytes(3))?,
            feats: gpu.buffer("triplane features", bytes(f))?,
            hid: [
                gpu.buffer("decoder hidden 0", bytes(hidden))?,
                gpu.buffer("decoder hidden 1", bytes(hidden))?,
            ],
            heads: gpu.buffer(
                "decoder heads",
                bytes(HEADS).max((rows / 8 * N_CUBE_WEIGHTS * 4) as u64),
            )?,
            axes: OnceLock::new(),
            decoder,
            planes,
        })
    }
}

impl DeviceField for DeviceTriplane<'_> {
    fn record_points<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        points: BufferSlice<'a>,
        samples: BufferSlice<'a>,
        count: u32,
    ) -> Result<()> {
        let d = &*self.decoder;
        let scale = d.host.deformation_scale;
        let heads = [
            (&d.sdf, HEAD_SDF),
            (&d.rgb, HEAD_RGB),
            (&d.deformation, HEAD_DEFORMATION),
            (&d.semantic, HEAD_SEMANTIC),
        ];
        debug_assert_eq!(HEAD_SEMANTIC + N_CLASSES, HEADS);
        let mut base = 0usize;
        while base < count as usize {
            let n = (count as usize - base).min(self.rows);
            field_points::record_pack(rec, points, &self.xyz, base as u32, n as u32)?;
            triplane_sample_rows(rec, &self.planes, &self.xyz, &self.feats, n)?;
            for (mlp, col) in heads {
                mlp.record(rec, &self.feats, &self.hid, &self.heads, HEADS, col, n)?;
            }
            decoder_out::record_samples(rec, &self.heads, samples, base as u32, n as u32, scale)?;
            base += n;
        }
        Ok(())
    }

    fn record_cube_weights<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        grid: &GridSpec,
        cubes: BufferSlice<'a>,
        weights: &'a Buffer,
        count: u32,
    ) -> Result<()> {
        if self.axes.get().is_none() {
            let table = self
                .gpu
                .buffer_from("triplane grid axes", &grid.axis_table())?;
            // A racing set can only come from this same call path; either table serves.
            let _ = self.axes.set((*grid, table));
        }
        let (g, axes) = self
            .axes
            .get()
            .ok_or_else(|| Error::internal("triplane field: axis table missing"))?;
        if g != grid {
            return Err(Error::invalid(format!(
                "triplane field: cube weights were asked for grid {:?} after grid {:?}; one device field \
                 serves one grid",
                grid.res, g.res
            )));
        }
        let n_cubes = u32::try_from(grid.n_cubes())
            .map_err(|_| Error::OverBudget(format!("grid {:?}: cube ids exceed u32", grid.res)))?;
        let per = self.rows / 8;
        let mlp = &self.decoder.weight;
        let mut base = 0usize;
        while base < count as usize {
            let n = (count as usize - base).min(per);
            field_points::record_cube_corners(
                rec,
                grid.res,
                cubes,
                axes,
                &self.xyz,
                base as u32,
                n as u32,
            )?;
            // [8n, 3C] features are the [n, 8*3C] corner-major net_weight input as they lie in memory.
            triplane_sample_rows(rec, &self.planes, &self.xyz, &self.feats, 8 * n)?;
            mlp.record(
                rec,
                &self.feats,
                &self.hid,
                &self.heads,
                N_CUBE_WEIGHTS,
                0,
                n,
            )?;
            decoder_out::record_weights(
                rec,
                &self.heads,
                cubes,
                weights,
                base as u32,
                n as u32,
                n_cubes,
            )?;
            base += n;
        }
        Ok(())
    }
}
