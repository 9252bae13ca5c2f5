//! The S-LRM forward pass on the CPU references of the kernels: the graph the GPU path mirrors op for op
//! (`nn::encoder`, `nn::transformer`, `nn::decoder`).
//!
//! Every step calls a `kernels::cpu` reference (matmul, attention, layernorm, add, unary, patch_embed,
//! pos_resize, conv_transpose, triplane_sample), in the order and with the operand layouts the GPU graph
//! uses, so a GPU/CPU comparison can be made per op. The few elementwise steps without a kernel of their own
//! (pixel normalisation, cls/position concatenation, the decoder output transforms) are written inline.
//!
//! [`CpuModel::forward`] records the intermediates under the names of `golden/slrm_tiny/case.safetensors`
//! (see that folder's README for every layout), so the golden test can compare each step.

use crate::error::{Error, Result};
use crate::field::{FieldSample, GridSpec, TriplaneField, N_CLASSES, N_CUBE_WEIGHTS};
use crate::kernels::cpu::add::add;
use crate::kernels::cpu::attention::{attention, AttnMask, AttnShape};
use crate::kernels::cpu::conv_transpose::conv_transpose2x2;
use crate::kernels::cpu::layernorm::{layernorm, Modulation};
use crate::kernels::cpu::matmul::matmul;
use crate::kernels::cpu::patch_embed::patch_embed;
use crate::kernels::cpu::pos_resize::resize_pos_table;
use crate::kernels::cpu::triplane_sample::sample_triplanes;
use crate::kernels::cpu::unary::unary;
use crate::kernels::Act;
use crate::nn::cameras::{CAMERA_DIM, N_VIEWS};
use crate::nn::config::ModelConfig;
use crate::nn::load::{
    adapter_merged, load_encoder, load_transformer, Branch, Decoder, Encoder, Linear, Mlp, Norm,
    Transformer,
};
use crate::nn::trace::Trace;
use crate::nn::weights::Weights;
use std::sync::Arc;

impl Linear {
    /// Rows `x [m, inp]` -> `[m, out]`.
    pub(crate) fn run(&self, x: &[f32], m: usize, act: Act) -> Vec<f32> {
        matmul(x, &self.w, self.b.as_deref(), m, self.inp, self.out, act)
    }
}

impl Norm {
    pub(crate) fn run(
        &self,
        x: &[f32],
        rows: usize,
        modulation: Option<Modulation<'_>>,
    ) -> Vec<f32> {
        let dim = self.gamma.len();
        layernorm(x, &self.gamma, &self.beta, rows, dim, self.eps, modulation)
    }
}

impl Mlp {
    pub(crate) fn run(&self, x: &[f32], m: usize) -> Vec<f32> {
        let mut h = x.to_vec();
        for (i, l) in self.layers.iter().enumerate() {
            let act = if i + 1 == self.layers.len() {
                Act::None
            } else {
                Act::Relu
            };
            h = l.run(&h, m, act);
        }
        h
    }
}

/// The S-LRM on the CPU references: encoder, transformer (one or two LoRA branches) and decoder.
#[derive(Debug, Clone)]
pub struct CpuModel {
    cfg: ModelConfig,
    encoder: Encoder,
    transformer: Transformer,
    adapter: Option<Transformer>,
    decoder: Arc<Decoder>,
}

/// Sizes the forward pass derives from the config.
#[derive(Debug, Clone, Copy)]
struct Dims {
    s: usize,
    p: usize,
    n: usize,
    n0: usize,
    tokens: usize,
    d: usize,
}

/// Checks the forward pass's inputs (shared by the CPU graph and the GPU model): six views of
/// `3 x s x s` finite values and six 16-value cameras, naming the offending value.
pub(crate) fn check_forward_inputs(images: &[f32], cameras: &[f32], s: usize) -> Result<()> {
    let want_img = N_VIEWS * 3 * s * s;
    if images.len() != want_img {
        return Err(Error::invalid(format!(
            "forward: images hold {} values, expected {N_VIEWS} x 3 x {s} x {s} = {want_img}",
            images.len()
        )));
    }
    if cameras.len() != N_VIEWS * CAMERA_DIM {
        return Err(Error::invalid(format!(
            "forward: cameras hold {} values, expected {N_VIEWS} x {CAMERA_DIM}",
            cameras.len()
        )));
    }
    if let Some(i) = images.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(format!(
            "forward: image value {i} is {}",
            images[i]
        )));
    }
    Ok(())
}

impl CpuModel {
    /// Loads every tensor of `weights` (layout checked against its config), merging LoRA at load with scale
    /// `1/r` (`W + (1/r) B A`).
    pub fn new(weights: &Weights) -> Result<Self> {
        Self::with_adapter(weights, None)
    }

    /// Like [`CpuModel::new`], plus an optional second LoRA adapter (a safetensors holding only the
    /// `transformer.*_lora_A/_B` tensors, e.g. the StdGEN++ face branch). The adapter is merged into its own
    /// copy of the base transformer weights (`W + (1/r) B' A'`, the main file's LoRA not applied), used by
    /// [`CpuModel::forward_branch`] with [`Branch::Adapter`]. An adapter needs base weights with unmerged
    /// LoRA, since a merged file no longer holds the plain `W`.
    pub fn with_adapter(weights: &Weights, adapter: Option<&Weights>) -> Result<Self> {
        let cfg = weights.config().clone();
        cfg.validate()?;
        weights.check_layout(&cfg)?;
        if cfg.camera_dim != CAMERA_DIM {
            return Err(Error::invalid(format!(
                "model config: camera_dim {} (the input cameras have {CAMERA_DIM} values)",
                cfg.camera_dim
            )));
        }
        let encoder = load_encoder(weights, &cfg)?;
        let transformer = load_transformer(weights, &cfg, &|key| weights.merged(key))?;
        let adapter = match adapter {
            None => None,
            Some(a) => {
                if weights.lora_merged() {
                    return Err(Error::invalid(
                        "a LoRA adapter needs base weights with unmerged LoRA; these have it merged",
                    ));
                }
                let scale = cfg.lora_scale;
                Some(load_transformer(weights, &cfg, &|key| {
                    adapter_merged(weights, a, key, scale)
                })?)
            }
        };
        let decoder = Arc::new(Decoder::load(weights, &cfg)?);
        Ok(CpuModel {
            cfg,
            encoder,
            transformer,
            adapter,
            decoder,
        })
    }

    /// The model config.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Whether a second adapter was loaded.
    pub fn has_adapter(&self) -> bool {
        self.adapter.is_some()
    }

    /// The decoder MLPs (shared by every field made from this model).
    pub fn decoder(&self) -> &Arc<Decoder> {
        &self.decoder
    }

    fn dims(&self) -> Dims {
        let c = &self.cfg;
        let n = c.input_image_size / c.vit_patch_size;
        Dims {
            s: c.input_image_size,
            p: c.vit_patch_size,
            n,
            n0: c.vit_native_image_size / c.vit_patch_size,
            tokens: n * n + 1,
            d: c.vit_hidden,
        }
    }

    /// Runs the main branch; see [`CpuModel::forward_branch`].
    pub fn forward(&self, images: &[f32], cameras: &[f32]) -> Result<Trace> {
        self.forward_branch(images, cameras, Branch::Main)
    }

    /// Runs encoder and transformer on `images` (`[6, 3, S, S]`, RGB in [0,1], S = `input_image_size`) and
    /// `cameras` (`[6, 16]`, e.g. [`crate::nn::cameras::INPUT_CAMERAS`]); returns every intermediate under its
    /// golden name, `planes` (`[1, 3, C, 2L, 2L]`) last.
    pub fn forward_branch(&self, images: &[f32], cameras: &[f32], branch: Branch) -> Result<Trace> {
        let dm = self.dims();
        check_forward_inputs(images, cameras, dm.s)?;
        let tr = match branch {
            Branch::Main => &self.transformer,
            Branch::Adapter => self.adapter.as_ref().ok_or_else(|| {
                Error::invalid("forward: Branch::Adapter requested but no adapter was loaded")
            })?,
        };
        let mut trace = Trace::default();
        let cond = self.encode(images, cameras, dm, &mut trace);
        self.triplanes(tr, &cond, dm, &mut trace);
        Ok(trace)
    }

    /// The encoder: returns the condition tokens `[6*(1+P), D]` (view-major).
    fn encode(&self, images: &[f32], cameras: &[f32], dm: Dims, trace: &mut Trace) -> Vec<f32> {
        let e = &self.encoder;
        let c = &self.cfg;
        let (v, d, t) = (N_VIEWS, dm.d, dm.tokens);
        let np = dm.n * dm.n;
        // ViTImageProcessor with mean = std = 0.5, in float32 like NumPy.
        let pixels: Vec<f32> = images.iter().map(|&x| (x - 0.5) / 0.5).collect();
        trace.record("enc_pixel_values", &[v, 3, dm.s, dm.s], &pixels);

        let proj = patch_embed(&pixels, &e.patch_w, &e.patch_b, v, dm.s, dm.s, dm.p, d);
        trace.record("enc_patch_proj", &[v, np, d], &proj);

        // HF interpolate_pos_encoding: the patch table is resized only when the grid differs; cls kept.
        let patch_pos = if dm.n == dm.n0 {
            e.pos[d..].to_vec()
        } else {
            resize_pos_table(&e.pos[d..], dm.n0, dm.n, d)
        };
        let mut pos = e.pos[..d].to_vec();
        pos.extend_from_slice(&patch_pos);
        trace.record("enc_pos_embed_interp", &[1, t, d], &pos);

        let mut h = vec![0f32; v * t * d];
        for view in 0..v {
            let dst = &mut h[view * t * d..(view + 1) * t * d];
            for (j, o) in dst[..d].iter_mut().enumerate() {
                *o = e.cls[j] + pos[j];
            }
            for (j, o) in dst[d..].iter_mut().enumerate() {
                *o = proj[view * np * d + j] + pos[d + j];
            }
        }
        trace.record("enc_embeddings", &[v, t, d], &h);

        let cam = e.cam0.run(cameras, v, Act::Silu);
        let cam = e.cam2.run(&cam, v, Act::None);
        trace.record("enc_camera_embeddings", &[1, v, d], &cam);
        trace.record("enc_adaln_input", &[v, d], &cam);
        // adaLN_modulation = Sequential(SiLU, Linear): the SiLU of the embedding is shared by every layer.
        let cam_act = unary(&cam, Act::Silu);

        let rows = v * t;
        let heads = c.vit_heads;
        for (i, l) in e.layers.iter().enumerate() {
            let ada = l.ada.run(&cam_act, v, Act::None);
            trace.record(format!("enc_layer{i}_adaln"), &[v, 4 * d], &ada);
            let modulation = |k: usize| Modulation {
                shift: &ada[k * d..],
                scale: &ada[(k + 1) * d..],
                rows_per_group: t,
                stride: 4 * d,
            };
            let x = l.ln_before.run(&h, rows, Some(modulation(0)));
            let qkv = l.qkv.run(&x, rows, Act::None);
            let shape = AttnShape {
                batch: v,
                heads,
                lq: t,
                lk: t,
                head_dim: d / heads,
                q_stride: 3 * d,
                kv_stride: 3 * d,
                mask: AttnMask::None,
            };
            let a = attention(&qkv, &qkv[d..], &qkv[2 * d..], &shape);
            let a = l.attn_out.run(&a, rows, Act::None);
            h = add(&h, &a);
            let x = l.ln_after.run(&h, rows, Some(modulation(2)));
            let m = l.fc1.run(&x, rows, Act::Gelu);
            let m = l.fc2.run(&m, rows, Act::None);
            h = add(&h, &m);
            trace.record(format!("enc_layer{i}_out"), &[v, t, d], &h);
        }
        let last = e.final_norm.run(&h, rows, None);
        trace.record("enc_last_hidden_state", &[v, t, d], &last);
        trace.record("tr_image_feats", &[1, v * t, d], &last);
        last
    }

    /// The triplane transformer and deconvolution; records `planes`.
    fn triplanes(&self, tr: &Transformer, cond: &[f32], dm: Dims, trace: &mut Trace) {
        let c = &self.cfg;
        let (e, lo) = (c.transformer_dim, c.triplane_low_res);
        let n_tok = 3 * lo * lo;
        let n_cond = N_VIEWS * dm.tokens;
        let heads = c.transformer_heads;
        let hd = e / heads;
        let mut x = tr.pos_embed.clone();
        for (i, b) in tr.blocks.iter().enumerate() {
            // Only block 0's sub-steps are in the golden file; recording all would cost memory at full size.
            let mut rec = |name: &str, data: &[f32]| {
                if i == 0 {
                    trace.record(format!("tr_layer0_{name}"), &[1, n_tok, e], data);
                }
            };
            let n1 = b.norm1.run(&x, n_tok, None);
            rec("norm1", &n1);
            let q = b.attn.cross_q.run(&n1, n_tok, Act::None);
            let kv = b.attn.cross_kv.run(cond, n_cond, Act::None);
            let shape = AttnShape {
                batch: 1,
                heads,
                lq: n_tok,
                lk: n_cond,
                head_dim: hd,
                q_stride: e,
                kv_stride: 2 * e,
                mask: AttnMask::None,
            };
            let a = attention(&q, &kv, &kv[e..], &shape);
            let ca = b.attn.cross_out.run(&a, n_tok, Act::None);
            rec("cross_attn", &ca);
            x = add(&x, &ca);
            let n2 = b.norm2.run(&x, n_tok, None);
            rec("norm2", &n2);
            let qkv = b.attn.self_qkv.run(&n2, n_tok, Act::None);
            let shape = AttnShape {
                batch: 1,
                heads,
                lq: n_tok,
                lk: n_tok,
                head_dim: hd,
                q_stride: 3 * e,
                kv_stride: 3 * e,
                mask: AttnMask::None,
            };
            let a = attention(&qkv, &qkv[e..], &qkv[2 * e..], &shape);
            let sa = b.attn.self_out.run(&a, n_tok, Act::None);
            rec("self_attn", &sa);
            x = add(&x, &sa);
            let n3 = b.norm3.run(&x, n_tok, None);
            rec("norm3", &n3);
            let m = b.mlp0.run(&n3, n_tok, Act::Gelu);
            let m = b.mlp3.run(&m, n_tok, Act::None);
            rec("mlp", &m);
            x = add(&x, &m);
            trace.record(format!("tr_layer{i}_out"), &[1, n_tok, e], &x);
        }
        let xn = tr.norm.run(&x, n_tok, None);
        trace.record("tr_norm_out", &[1, n_tok, e], &xn);
        let ch = c.triplane_dim;
        let hi = 2 * lo;
        // Tokens are plane-major and channels-last, exactly the [3, L*L, E] the deconvolution reads.
        let planes = conv_transpose2x2(&xn, &tr.deconv_w, &tr.deconv_b, 3, lo, lo, e, ch);
        trace.record("tr_deconv_out", &[3, ch, hi, hi], &planes);
        trace.record("planes", &[1, 3, ch, hi, hi], &planes);
    }

    /// The triplane field of `planes` (`[3, C, R, R]`, e.g. the `planes` of a [`Trace`]), decoded by this
    /// model's decoder on the CPU (and uploaded with it when an extraction binds it to a device).
    pub fn field(&self, planes: Vec<f32>) -> Result<TriplaneField> {
        TriplaneField::new(self.decoder.clone(), planes)
    }

    /// Every decoder output at `points` under the golden names (`points_*`), on host `planes`; see
    /// [`Decoder::decode_points`].
    pub fn decode_points(
        &self,
        planes: &[f32],
        points: &[[f32; 3]],
        weight_groups: &[[u32; 8]],
    ) -> Result<Trace> {
        self.decoder.decode_points(planes, points, weight_groups)
    }

    /// The net_weight input of `cubes` of `grid` on host `planes`; see [`Decoder::cube_weight_input`].
    pub fn cube_weight_input(&self, planes: &[f32], grid: &GridSpec, cubes: &[u32]) -> Vec<f32> {
        self.decoder.cube_weight_input(planes, grid, cubes)
    }
}

/// Points decoded per batch, so a dense grid never needs one huge feature matrix.
const POINT_CHUNK: usize = 8192;

/// Decoder heads of one batch of points.
struct Heads {
    feats: Vec<f32>,
    sdf: Vec<f32>,
    deformation_raw: Vec<f32>,
    rgb_logits: Vec<f32>,
    semantic_logits: Vec<f32>,
}

impl Decoder {
    /// Sampled features `[m, 3C]` (concat of plane 0, 1, 2).
    fn features(&self, planes: &[f32], points: &[[f32; 3]]) -> Vec<f32> {
        sample_triplanes(planes, self.channels, self.res, points)
    }

    fn heads(&self, planes: &[f32], points: &[[f32; 3]]) -> Heads {
        let d = self;
        let m = points.len();
        let feats = self.features(planes, points);
        Heads {
            sdf: d.sdf.run(&feats, m),
            deformation_raw: d.deformation.run(&feats, m),
            rgb_logits: d.rgb.run(&feats, m),
            semantic_logits: d.semantic.run(&feats, m),
            feats,
        }
    }

    fn deformation(&self, raw: f32) -> f32 {
        self.deformation_scale * raw.tanh()
    }

    /// Decoder input of net_weight for `cubes` of `grid`: `[n, 8*3C]`, the features of the cube's 8
    /// undeformed corner vertices concatenated in corner order k = (k&1, k>>1&1, k>>2&1). Cubes outside the
    /// grid get zeros.
    pub fn cube_weight_input(&self, planes: &[f32], grid: &GridSpec, cubes: &[u32]) -> Vec<f32> {
        let f = 3 * self.channels;
        let n_cubes = grid.n_cubes();
        let mut corners = Vec::with_capacity(8 * cubes.len());
        for &c in cubes {
            if u64::from(c) >= n_cubes {
                // Placeholder corners; their features are zeroed below.
                corners.extend([[0.0; 3]; 8]);
                continue;
            }
            let cc = grid.cube_coord(u64::from(c));
            for k in 0..8 {
                corners.push(grid.vertex_position(GridSpec::cube_corner(cc, k)));
            }
        }
        let mut feats = self.features(planes, &corners);
        for (i, &c) in cubes.iter().enumerate() {
            if u64::from(c) >= n_cubes {
                feats[i * 8 * f..(i + 1) * 8 * f].fill(0.0);
            }
        }
        feats
    }

    /// Every decoder output at `points`, under the golden names (`points_*`, leading batch dimension 1).
    /// `weight_groups` lists, per row, 8 point indices used as the corners of one cube for net_weight.
    pub fn decode_points(
        &self,
        planes: &[f32],
        points: &[[f32; 3]],
        weight_groups: &[[u32; 8]],
    ) -> Result<Trace> {
        let m = points.len();
        if let Some(g) = weight_groups.iter().flatten().find(|&&i| i as usize >= m) {
            return Err(Error::invalid(format!(
                "decode_points: weight group index {g} is not below the {m} points"
            )));
        }
        let c = self.channels;
        let h = self.heads(planes, points);
        let mut t = Trace::default();
        let mut plane_major = vec![0f32; 3 * m * c];
        for p in 0..m {
            for plane in 0..3 {
                let src = &h.feats[(p * 3 + plane) * c..][..c];
                plane_major[(plane * m + p) * c..][..c].copy_from_slice(src);
            }
        }
        t.record("points_sampled_features", &[1, 3, m, c], &plane_major);
        t.record("points_decoder_input", &[1, m, 3 * c], &h.feats);
        t.record("points_sdf", &[1, m, 1], &h.sdf);
        t.record("points_deformation_raw", &[1, m, 3], &h.deformation_raw);
        let dfm: Vec<f32> = h
            .deformation_raw
            .iter()
            .map(|&r| self.deformation(r))
            .collect();
        t.record("points_deformation", &[1, m, 3], &dfm);
        t.record("points_rgb_logits", &[1, m, 3], &h.rgb_logits);
        let rgb: Vec<f32> = h.rgb_logits.iter().map(|&x| rgb_of(x)).collect();
        t.record("points_rgb", &[1, m, 3], &rgb);
        t.record(
            "points_semantic_logits",
            &[1, m, N_CLASSES],
            &h.semantic_logits,
        );
        let mut sem = h.semantic_logits.clone();
        sem.chunks_exact_mut(N_CLASSES).for_each(softmax);
        t.record("points_semantic", &[1, m, N_CLASSES], &sem);
        let f = 3 * c;
        let mut winput = Vec::with_capacity(weight_groups.len() * 8 * f);
        for g in weight_groups {
            for &i in g {
                winput.extend_from_slice(&h.feats[i as usize * f..][..f]);
            }
        }
        let w = self.weights_of(&winput, weight_groups.len());
        t.record(
            "points_weight",
            &[1, weight_groups.len(), N_CUBE_WEIGHTS],
            &w,
        );
        Ok(t)
    }

    /// `0.1 * net_weight(input)` for `n` rows of `8*3C`.
    fn weights_of(&self, input: &[f32], n: usize) -> Vec<f32> {
        let mut w = self.weight.run(input, n);
        for v in &mut w {
            *v *= 0.1;
        }
        w
    }
}

/// `sigmoid(x) * (1 + 2*0.001) - 0.001` in f32, as the reference's OSGDecoder.
fn rgb_of(x: f32) -> f32 {
    let s = 1.0 / (1.0 + (-x).exp());
    s * 1.002 - 0.001
}

/// Softmax over one row, max-subtracted like PyTorch.
fn softmax(row: &mut [f32]) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0f32;
    for v in row.iter_mut() {
        *v = (*v - max).exp();
        sum += *v;
    }
    for v in row.iter_mut() {
        *v /= sum;
    }
}

impl Decoder {
    /// Decodes in chunks of [`POINT_CHUNK`]; entries beyond the shorter of the two slices are left as they are.
    pub(crate) fn eval_points_cpu(
        &self,
        planes: &[f32],
        points: &[[f32; 3]],
        out: &mut [FieldSample],
    ) {
        let n = points.len().min(out.len());
        for (pts, outs) in points[..n]
            .chunks(POINT_CHUNK)
            .zip(out[..n].chunks_mut(POINT_CHUNK))
        {
            let h = self.heads(planes, pts);
            for (i, o) in outs.iter_mut().enumerate() {
                let mut sem = [0f32; N_CLASSES];
                sem.copy_from_slice(&h.semantic_logits[i * N_CLASSES..][..N_CLASSES]);
                softmax(&mut sem);
                *o = FieldSample {
                    sdf: h.sdf[i],
                    semantics: sem,
                    rgb: std::array::from_fn(|a| rgb_of(h.rgb_logits[i * 3 + a])),
                    deformation: std::array::from_fn(|a| {
                        self.deformation(h.deformation_raw[i * 3 + a])
                    }),
                    pad: 0.0,
                };
            }
        }
    }

    /// Corner features are sampled at the undeformed lattice vertices of `grid` (as the reference feeds
    /// net_weight); cubes outside `grid` get zeros.
    pub(crate) fn cube_weights_cpu(
        &self,
        planes: &[f32],
        grid: &GridSpec,
        cubes: &[u32],
        out: &mut [[f32; N_CUBE_WEIGHTS]],
    ) {
        let n = cubes.len().min(out.len());
        let chunk = (POINT_CHUNK / 8).max(1);
        for (cs, os) in cubes[..n].chunks(chunk).zip(out[..n].chunks_mut(chunk)) {
            let input = self.cube_weight_input(planes, grid, cs);
            let w = self.weights_of(&input, cs.len());
            for (i, (o, &c)) in os.iter_mut().zip(cs).enumerate() {
                if u64::from(c) >= grid.n_cubes() {
                    *o = [0.0; N_CUBE_WEIGHTS];
                } else {
                    o.copy_from_slice(&w[i * N_CUBE_WEIGHTS..][..N_CUBE_WEIGHTS]);
                }
            }
        }
    }
}
