//! StdGEN's `UNetMV2DConditionModel` on the GPU: the multi-view UNet and the canonicalization main and
//! reference UNets ([`UNetKind`]), from a diffusers component folder with every key and shape checked.
//!
//! As the original computes it (diffusers 0.27 blocks, StdGEN's attention processors as the released
//! inference installs them):
//! - `emb = time_embedding(t_emb) (+ class_embedding(class_labels))`, both Linear-SiLU-Linear, no activation
//!   afterwards; `t_emb` is the sinusoidal embedding of the timestep (kernel `timestep_embedding`).
//! - ResnetBlock2D: `h = conv1(SiLU(GN1 x)) + time_emb_proj(SiLU(emb))`, `h = conv2(SiLU(GN2 h))`,
//!   `out = shortcut(x) + h`. The per-(row, channel) time term is added with a `k = 1` matmul against a
//!   row of ones accumulating into conv1's output (an exact broadcast).
//! - Transformer2D (linear projection): `GN(eps 1e-6)` -> tokens -> `proj_in` -> one block -> `proj_out`
//!   -> `+ input`. The block: `x += attn1(LN1 x)`, (multi-view) `x += attn_mv(LN_mv x)`,
//!   `x += attn2(LN2 x, context)`, `x += ff(LN3 x)` with the GEGLU feed-forward.
//!   - `attn1` multi-view: joint colour/normal attention, row `r` of the first batch half and row `r` of the
//!     second attend over their concatenated tokens (a strided copy pairs them, another splits them back).
//!   - `attn_mv`: row-wise multi-view attention, `(b v) (h w) c -> (b h) (v w) c` and back.
//!   - `attn1` canonical: plain self-attention; the reference UNet ([`RefMode::Write`]) stores every
//!     block's `LN1 x`, and the main UNet ([`RefMode::Read`]) attends with keys/values over
//!     `cat(LN1 x, stored)` along the tokens.
//! - Down blocks push their skips (conv_in output, each (resnet, transformer) pair, each downsampler); up
//!   blocks pop them, concatenated after the hidden state on channels.
//! - Multi-view only, between the mid and the up blocks: the elevation and focal regressors on
//!   `cat(pool[:n/2], pool[n/2:], -1)` (`pool` = spatial mean of the mid output), the mean over views,
//!   `camera_embedding(cat(sin, cos))` repeated per view and added to `emb` for the up blocks.
//!
//! No score matrix is ever materialised: every attention runs on the fused online-softmax kernel.

use crate::error::{Error, Result};
use crate::gpu::{Budget, DType, Gpu, Recorder, Tensor};
use crate::kernels::add::add;
use crate::kernels::attention::record_attention;
use crate::kernels::conv2d::{conv2d, Conv2dShape};
use crate::kernels::cpu::attention::{AttnMask, AttnShape};
use crate::kernels::cpu::strided_copy::CopyLayout;
use crate::kernels::geglu::geglu;
use crate::kernels::group_norm::group_norm;
use crate::kernels::matmul::{record_matmul_strided, MatmulLayout, Residual};
use crate::kernels::strided_copy::strided_copy;
use crate::kernels::timestep_embedding::{timestep_embedding, TimestepEmbedding};
use crate::kernels::unary::unary;
use crate::kernels::upsample_nearest::upsample_nearest;
use crate::kernels::Act;
pub use crate::nn::device::ForwardStats;
use crate::nn::device::{upload_weight, DevLinear, DevNorm, Run, WeightPrecision};
pub use crate::nn::diffusion::unet_config::{UNetConfig, UNetKind};
use crate::nn::diffusion::vae::{record_resnet_out, Conv, Norm};
use crate::nn::load::{Linear, Norm as LnParams};
use crate::nn::trace::Trace;
use crate::nn::weights::{check_layout_lists, TensorFile};
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;

/// GPU time of a UNet forward is reported per block under stage names that start with this prefix:
/// [`STAGE_EMBED`], [`STAGE_CONV_IN`], [`STAGE_DOWN`]`[i]`, [`STAGE_MID`], [`STAGE_POSE`], [`STAGE_UP`]`[i]`,
/// [`STAGE_OUT`].
pub const STAGE: &str = "unet";
/// Stage of the time and class embeddings.
pub const STAGE_EMBED: &str = "unet embed";
/// Stage of `conv_in`.
pub const STAGE_CONV_IN: &str = "unet conv_in";
/// Stages of the down blocks, by index (the config allows up to 8 levels).
pub const STAGE_DOWN: [&str; 8] = [
    "unet down0",
    "unet down1",
    "unet down2",
    "unet down3",
    "unet down4",
    "unet down5",
    "unet down6",
    "unet down7",
];
/// Stage of the mid block.
pub const STAGE_MID: &str = "unet mid";
/// Stage of the multi-view pose regressors and camera embedding.
pub const STAGE_POSE: &str = "unet pose";
/// Stages of the up blocks, by index (their skip concatenations and upsamplers included).
pub const STAGE_UP: [&str; 8] = [
    "unet up0", "unet up1", "unet up2", "unet up3", "unet up4", "unet up5", "unet up6", "unet up7",
];
/// Stage of `conv_norm_out` and `conv_out`.
pub const STAGE_OUT: &str = "unet out";
/// The weights file inside a diffusers component folder.
pub const WEIGHTS_FILE: &str = "diffusion_pytorch_model.safetensors";
/// Epsilon of the transformers' GroupNorm (diffusers `Transformer2DModel`).
const TRANSFORMER_GN_EPS: f32 = 1e-6;
/// Epsilon of the transformer blocks' LayerNorms.
const LN_EPS: f32 = 1e-5;
/// The golden runs trace the sub-blocks of this transformer (`unet_tr_*`, `ref_tr_*`).
const TRACED_TRANSFORMER: &str = "down_blocks.1.attentions.0";
/// Width of the multi-view pose regressors, hard-coded in the original class.
const REGRESS_HIDDEN: usize = 1280;

/// Whether a UNet is loaded to run the whole network or only as the canonicalization reference UNet
/// (which stops after the last stored `LN1 x`, so its output convolutions and the last transformer's tail
/// are not loaded; the released checkpoint holds them, unused).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UNetRole {
    /// The whole network.
    Full,
    /// The reference UNet of canonicalization.
    Reference,
}

/// How the canonical UNet's `attn1` treats the reference tokens.
pub enum RefMode<'r> {
    /// Plain self-attention (or, for the multi-view UNet, its joint attention).
    None,
    /// Reference UNet: store every block's `LN1 x` ([`UNetOutput::reference`]).
    Write,
    /// Main UNet: keys and values over `cat(LN1 x, stored)`, the stored tensors in forward order.
    Read(&'r [Tensor]),
}

/// What a forward pass needs besides the weights.
pub struct UNetInput<'a> {
    /// The sample `[n, in_channels, h, w]`, NCHW.
    pub sample: &'a [f32],
    /// Its shape.
    pub shape: [usize; 4],
    /// The timestep of every row.
    pub timestep: f32,
    /// Context tokens `[n, context_len, cross_attention_dim]`.
    pub context: &'a [f32],
    /// Tokens per row of the context.
    pub context_len: usize,
    /// Class labels `[n, projection_class_embeddings_input_dim]` (multi-view; `None` for canonical UNets,
    /// which run without them at inference).
    pub class_labels: Option<&'a [f32]>,
}

/// What a forward pass gives back.
pub struct UNetOutput {
    /// The prediction `[n, out_channels, h, w]` (empty for the reference UNet).
    pub sample: Vec<f32>,
    /// Multi-view: the pose prediction `[n / (2 * num_views), 2]` (elevation, focal per object).
    pub pose: Vec<f32>,
    /// Reference UNet: every block's `LN1 x` `[n, hw, C]` in forward order, on the device.
    pub reference: Vec<Tensor>,
}

struct Resnet {
    norm1: Norm<Tensor>,
    conv1: Conv<Tensor>,
    temb: DevLinear,
    norm2: Norm<Tensor>,
    conv2: Conv<Tensor>,
    shortcut: Option<Conv<Tensor>>,
}

/// One attention's projections: q from the block's tokens, k|v packed from its key/value source.
struct Attn {
    q: DevLinear,
    kv: DevLinear,
    out: DevLinear,
}

/// Everything of a transformer block after `LN1` (absent for the reference UNet's last transformer).
struct BlockTail {
    attn1: Attn,
    mv: Option<(DevNorm, Attn)>,
    norm2: DevNorm,
    attn2: Attn,
    norm3: DevNorm,
    ff1: DevLinear,
    ff2: DevLinear,
    proj_out: Conv<Tensor>,
}

struct Transformer {
    key: String,
    norm: Norm<Tensor>,
    proj_in: Conv<Tensor>,
    norm1: DevNorm,
    tail: Option<BlockTail>,
    heads: usize,
}

struct Level {
    resnets: Vec<Resnet>,
    attns: Vec<Transformer>,
    sampler: Option<Conv<Tensor>>,
}

struct Regressor {
    lin_in: DevLinear,
    blocks: Vec<(DevLinear, DevLinear)>,
    lin_out: DevLinear,
}

struct Pose {
    elevation: Regressor,
    focal: Regressor,
    cam1: DevLinear,
    cam2: DevLinear,
}

struct Net {
    conv_in: Conv<Tensor>,
    time1: DevLinear,
    time2: DevLinear,
    class: Option<(DevLinear, DevLinear)>,
    downs: Vec<Level>,
    mid: (Resnet, Transformer, Resnet),
    pose: Option<Pose>,
    ups: Vec<Level>,
    out: Option<(Norm<Tensor>, Conv<Tensor>)>,
}

/// Where the [`Loader`] takes tensors from: the (already checked) weights file, or deterministic random
/// values in the shapes a config implies ([`UNet::random`]).
trait Source {
    /// Names the source in errors.
    fn shown(&self) -> &str;
    /// The shape of tensor `key`.
    fn shape(&self, key: &str) -> Result<Vec<usize>>;
    /// The values of tensor `key`, row-major.
    fn values(&self, key: &str) -> Result<Vec<f32>>;
}

impl Source for TensorFile {
    fn shown(&self) -> &str {
        self.path()
    }

    fn shape(&self, key: &str) -> Result<Vec<usize>> {
        Ok(TensorFile::shape(self, key)?.to_vec())
    }

    fn values(&self, key: &str) -> Result<Vec<f32>> {
        let data = self.f32(key)?.into_owned();
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::WeightMismatch(format!(
                "{}: tensor {key} holds {} at index {i}",
                self.path(),
                data[i]
            )));
        }
        Ok(data)
    }
}

/// Deterministic random weights in the layout of a config: matrices and kernels uniform in
/// `±1/sqrt(fan_in)` (fan-in = every axis but the first), biases uniform in `±0.02`, norm scales 1.
struct RandomSource {
    layout: std::collections::HashMap<String, Vec<usize>>,
    seed: u64,
}

impl RandomSource {
    fn new(layout: Vec<(String, Vec<usize>)>, seed: u64) -> RandomSource {
        RandomSource {
            layout: layout.into_iter().collect(),
            seed,
        }
    }
}

impl Source for RandomSource {
    fn shown(&self) -> &str {
        "random UNet weights"
    }

    fn shape(&self, key: &str) -> Result<Vec<usize>> {
        self.layout.get(key).cloned().ok_or_else(|| {
            Error::internal(format!(
                "random UNet weights: {key} is not in the config's layout"
            ))
        })
    }

    fn values(&self, key: &str) -> Result<Vec<f32>> {
        let shape = self.shape(key)?;
        let numel: usize = shape.iter().product();
        let is_norm_scale = shape.len() == 1 && key.contains("norm") && key.ends_with(".weight");
        if is_norm_scale {
            return Ok(vec![1.0; numel]);
        }
        let scale = if shape.len() == 1 {
            0.02
        } else {
            1.0 / (shape[1..].iter().product::<usize>() as f32).sqrt()
        };
        // splitmix64 seeded by the seed and an FNV-1a hash of the key: each tensor is independent of the
        // order in which the loader asks for it.
        let mut state = key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        }) ^ self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        Ok((0..numel)
            .map(|_| {
                state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
                z ^= z >> 31;
                // 24 random bits -> [-1, 1).
                let u = (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0;
                u * scale
            })
            .collect())
    }
}

/// Reads tensors by key from a [`Source`] and uploads them.
struct Loader<'f> {
    gpu: &'f Gpu,
    budget: &'f Arc<Budget>,
    src: &'f dyn Source,
    /// Storage of the conv and Linear weights (biases and norms stay f32).
    dtype: DType,
}

impl Loader<'_> {
    fn values(&self, key: &str) -> Result<Vec<f32>> {
        self.src.values(key)
    }

    fn tensor(&self, key: &str, shape: &[usize]) -> Result<Tensor> {
        Tensor::from_slice(self.gpu, self.budget, key, shape, &self.values(key)?)
    }

    fn weight(&self, key: &str, shape: &[usize]) -> Result<Tensor> {
        upload_weight(
            self.dtype,
            self.gpu,
            self.budget,
            key,
            shape,
            &self.values(key)?,
        )
    }

    fn conv(&self, key: &str, cout: usize, cin: usize, k: usize) -> Result<Conv<Tensor>> {
        Ok(Conv {
            w: self.weight(&format!("{key}.weight"), &[cout, cin, k, k])?,
            b: self.tensor(&format!("{key}.bias"), &[cout])?,
            cin,
            cout,
            k,
        })
    }

    fn group_norm(&self, key: &str, c: usize) -> Result<Norm<Tensor>> {
        Ok(Norm {
            gamma: self.tensor(&format!("{key}.weight"), &[c])?,
            beta: self.tensor(&format!("{key}.bias"), &[c])?,
        })
    }

    fn layer_norm(&self, key: &str) -> Result<DevNorm> {
        let n = LnParams {
            gamma: self.values(&format!("{key}.weight"))?,
            beta: self.values(&format!("{key}.bias"))?,
            eps: LN_EPS,
        };
        DevNorm::upload(self.gpu, self.budget, key, &n)
    }

    /// A Linear layer whose weight rows are the concatenation of `keys`' weights (q|k|v packing).
    fn linear(&self, keys: &[String], bias: bool) -> Result<DevLinear> {
        let mut w = Vec::new();
        let mut b = Vec::new();
        let mut out = 0;
        let mut inp = 0;
        for k in keys {
            let wk = format!("{k}.weight");
            let shape = self.src.shape(&wk)?;
            let &[o, i] = shape.as_slice() else {
                return Err(Error::WeightMismatch(format!(
                    "{}: {wk} is {shape:?}, not 2-D",
                    self.src.shown()
                )));
            };
            out += o;
            inp = i;
            w.extend_from_slice(&self.values(&wk)?);
            if bias {
                b.extend_from_slice(&self.values(&format!("{k}.bias"))?);
            }
        }
        let name = keys.join("|");
        let l = Linear::from_parts(&name, w, &[out, inp], if bias { Some(b) } else { None })?;
        DevLinear::upload_with(self.gpu, self.budget, &name, &l, self.dtype)
    }

    fn lin(&self, key: &str, bias: bool) -> Result<DevLinear> {
        self.linear(&[key.to_string()], bias)
    }

    fn resnet(&self, key: &str, cin: usize, cout: usize) -> Result<Resnet> {
        Ok(Resnet {
            norm1: self.group_norm(&format!("{key}.norm1"), cin)?,
            conv1: self.conv(&format!("{key}.conv1"), cout, cin, 3)?,
            temb: self.lin(&format!("{key}.time_emb_proj"), true)?,
            norm2: self.group_norm(&format!("{key}.norm2"), cout)?,
            conv2: self.conv(&format!("{key}.conv2"), cout, cout, 3)?,
            shortcut: if cin != cout {
                Some(self.conv(&format!("{key}.conv_shortcut"), cout, cin, 1)?)
            } else {
                None
            },
        })
    }

    fn attn(&self, key: &str) -> Result<Attn> {
        Ok(Attn {
            q: self.lin(&format!("{key}.to_q"), false)?,
            kv: self.linear(&[format!("{key}.to_k"), format!("{key}.to_v")], false)?,
            out: self.lin(&format!("{key}.to_out.0"), true)?,
        })
    }

    fn transformer(
        &self,
        key: &str,
        c: usize,
        heads: usize,
        mv: bool,
        tail: bool,
    ) -> Result<Transformer> {
        let b = format!("{key}.transformer_blocks.0");
        // proj_in/proj_out are Linear [C, C]; they run as 1x1 convs between NCHW and tokens.
        let proj = |p: &str| -> Result<Conv<Tensor>> {
            Ok(Conv {
                w: self.weight(&format!("{key}.{p}.weight"), &[c, c, 1, 1])?,
                b: self.tensor(&format!("{key}.{p}.bias"), &[c])?,
                cin: c,
                cout: c,
                k: 1,
            })
        };
        let tail = if tail {
            Some(BlockTail {
                attn1: self.attn(&format!("{b}.attn1"))?,
                mv: if mv {
                    Some((
                        self.layer_norm(&format!("{b}.norm_mv"))?,
                        self.attn(&format!("{b}.attn_mv"))?,
                    ))
                } else {
                    None
                },
                norm2: self.layer_norm(&format!("{b}.norm2"))?,
                attn2: self.attn(&format!("{b}.attn2"))?,
                norm3: self.layer_norm(&format!("{b}.norm3"))?,
                ff1: self.lin(&format!("{b}.ff.net.0.proj"), true)?,
                ff2: self.lin(&format!("{b}.ff.net.2"), true)?,
                proj_out: proj("proj_out")?,
            })
        } else {
            None
        };
        Ok(Transformer {
            key: key.to_string(),
            norm: self.group_norm(&format!("{key}.norm"), c)?,
            proj_in: proj("proj_in")?,
            norm1: self.layer_norm(&format!("{b}.norm1"))?,
            tail,
            heads,
        })
    }

    fn regressor(&self, key: &str, blocks: usize) -> Result<Regressor> {
        Ok(Regressor {
            lin_in: self.lin(&format!("{key}.linear_in.0"), true)?,
            blocks: (0..blocks)
                .map(|j| {
                    Ok((
                        self.lin(&format!("{key}.blocks.{j}.linear1"), true)?,
                        self.lin(&format!("{key}.blocks.{j}.linear2"), true)?,
                    ))
                })
                .collect::<Result<_>>()?,
            lin_out: self.lin(&format!("{key}.linear_out"), true)?,
        })
    }
}

/// A UNet on the device.
pub struct UNet {
    gpu: Gpu,
    cfg: UNetConfig,
    role: UNetRole,
    net: Net,
    /// Device bytes of the weights.
    weight_bytes: u64,
}

/// The size of a feature map as it flows through the network.
#[derive(Debug, Clone, Copy)]
struct Size {
    n: usize,
    h: usize,
    w: usize,
}

impl Size {
    fn hw(&self) -> usize {
        self.h * self.w
    }
}

/// Buffers of one forward pass that every block shares: the budget, a row of ones (the time-embedding
/// broadcast) and the context.
struct Ctx<'a> {
    b: Arc<Budget>,
    ones: Tensor,
    context: Tensor,
    context_len: usize,
    mode: &'a RefMode<'a>,
    stored: Vec<Tensor>,
    /// Index of the next reference tensor a [`RefMode::Read`] block takes.
    next_ref: usize,
    prefix: &'static str,
    /// The stage the block being recorded reports its GPU time under.
    stage: &'static str,
}

impl UNet {
    /// Loads a diffusers UNet folder (`config.json`, `diffusion_pytorch_model.safetensors`) in `role`:
    /// the config is parsed, every key and shape of the weights checked against the layout it implies
    /// (missing, unexpected and mis-shaped tensors named in one error), then the weights are uploaded as
    /// the file stores them ([`WeightPrecision::Stored`]).
    pub fn load(gpu: &Gpu, dir: &Path, role: UNetRole) -> Result<UNet> {
        UNet::load_with(gpu, dir, role, WeightPrecision::Stored)
    }

    /// [`UNet::load`] with every conv and Linear weight stored in `precision` (biases and norms stay
    /// f32; f16 halves the device memory, the sums stay f32).
    pub fn load_with(
        gpu: &Gpu,
        dir: &Path,
        role: UNetRole,
        precision: WeightPrecision,
    ) -> Result<UNet> {
        if !dir.is_dir() {
            return Err(Error::invalid(format!(
                "UNet folder {} does not exist or is not a folder",
                dir.display()
            )));
        }
        let cfg = UNetConfig::from_dir(dir)?;
        Self::check_role(&cfg, role, &dir.display().to_string())?;
        let path = dir.join(WEIGHTS_FILE);
        if !path.is_file() {
            return Err(Error::invalid(format!(
                "UNet folder {}: no {WEIGHTS_FILE}",
                dir.display()
            )));
        }
        let file = TensorFile::open(&path)?;
        let have: Vec<(String, Vec<usize>)> = file.layout().into_iter().collect();
        // The regressors' width is hard-coded in the original class (1280); take it from the checkpoint.
        let regress_hidden = match cfg.kind {
            UNetKind::Multiview => file
                .layout()
                .get("elevation_regressor.linear_in.0.weight")
                .and_then(|s| s.first().copied())
                .unwrap_or(REGRESS_HIDDEN),
            UNetKind::Canonical => 0,
        };
        check_layout_lists(&cfg.expected_layout(regress_hidden), &have)
            .map_err(|e| Error::WeightMismatch(format!("{}: {}", path.display(), e.message())))?;
        Self::build(gpu, cfg, role, &file, precision.resolve(&file))
    }

    /// A UNet of `cfg` in `role` with deterministic random weights from `seed` (see the loader's
    /// `RandomSource`: uniform with a fan-in scale, f32), built by the same walk as [`UNet::load`]; the
    /// pose regressors take the original's width of 1280. For benchmarks and tests of full-size shapes
    /// without a checkpoint; the outputs mean nothing.
    pub fn random(gpu: &Gpu, cfg: &UNetConfig, role: UNetRole, seed: u64) -> Result<UNet> {
        Self::check_role(cfg, role, "random UNet")?;
        let regress_hidden = match cfg.kind {
            UNetKind::Multiview => REGRESS_HIDDEN,
            UNetKind::Canonical => 0,
        };
        let src = RandomSource::new(cfg.expected_layout(regress_hidden), seed);
        Self::build(gpu, cfg.clone(), role, &src, DType::F32)
    }

    /// Refuses a reference role for a multi-view config; `shown` names the UNet.
    fn check_role(cfg: &UNetConfig, role: UNetRole, shown: &str) -> Result<()> {
        if role == UNetRole::Reference && cfg.kind != UNetKind::Canonical {
            return Err(Error::invalid(format!(
                "{shown}: only a canonicalization UNet (num_views 1) can be the reference UNet"
            )));
        }
        Ok(())
    }

    /// Uploads the network of `cfg` from `src`.
    fn build(
        gpu: &Gpu,
        cfg: UNetConfig,
        role: UNetRole,
        src: &dyn Source,
        dtype: DType,
    ) -> Result<UNet> {
        let budget = Budget::new(u64::MAX);
        let ld = Loader {
            gpu,
            budget: &budget,
            src,
            dtype,
        };
        let net = Self::load_net(&ld, &cfg, role)?;
        Ok(UNet {
            gpu: gpu.clone(),
            cfg,
            role,
            net,
            weight_bytes: budget.used(),
        })
    }

    fn load_net(ld: &Loader<'_>, cfg: &UNetConfig, role: UNetRole) -> Result<Net> {
        let boc = &cfg.block_out_channels;
        let levels = boc.len();
        let mv = cfg.kind == UNetKind::Multiview;
        let mut downs = Vec::new();
        let mut cin = boc[0];
        for (i, &c) in boc.iter().enumerate() {
            let mut resnets = Vec::new();
            let mut attns = Vec::new();
            for j in 0..cfg.layers_per_block {
                resnets.push(ld.resnet(
                    &format!("down_blocks.{i}.resnets.{j}"),
                    if j == 0 { cin } else { c },
                    c,
                )?);
                if cfg.down_attention[i] {
                    attns.push(ld.transformer(
                        &format!("down_blocks.{i}.attentions.{j}"),
                        c,
                        cfg.heads[i],
                        mv,
                        true,
                    )?);
                }
            }
            let sampler = if i + 1 < levels {
                Some(ld.conv(&format!("down_blocks.{i}.downsamplers.0.conv"), c, c, 3)?)
            } else {
                None
            };
            downs.push(Level {
                resnets,
                attns,
                sampler,
            });
            cin = c;
        }
        let last = boc[levels - 1];
        let mid = (
            ld.resnet("mid_block.resnets.0", last, last)?,
            ld.transformer(
                "mid_block.attentions.0",
                last,
                cfg.heads[levels - 1],
                mv,
                true,
            )?,
            ld.resnet("mid_block.resnets.1", last, last)?,
        );
        let mut ups = Vec::new();
        for i in 0..levels {
            let (_, ins, out) = cfg.up_channels(i);
            let mut resnets = Vec::new();
            let mut attns = Vec::new();
            for (j, &ci) in ins.iter().enumerate() {
                resnets.push(ld.resnet(&format!("up_blocks.{i}.resnets.{j}"), ci, out)?);
                if cfg.up_attention[i] {
                    // The reference UNet stops after the last transformer's LN1.
                    let tail =
                        !(role == UNetRole::Reference && i + 1 == levels && j + 1 == ins.len());
                    attns.push(ld.transformer(
                        &format!("up_blocks.{i}.attentions.{j}"),
                        out,
                        cfg.up_heads(i),
                        mv,
                        tail,
                    )?);
                }
            }
            let sampler = if i + 1 < levels {
                Some(ld.conv(&format!("up_blocks.{i}.upsamplers.0.conv"), out, out, 3)?)
            } else {
                None
            };
            ups.push(Level {
                resnets,
                attns,
                sampler,
            });
        }
        let pose = if mv {
            Some(Pose {
                elevation: ld.regressor("elevation_regressor", cfg.num_regress_blocks)?,
                focal: ld.regressor("focal_regressor", cfg.num_regress_blocks)?,
                cam1: ld.lin("camera_embedding.linear_1", true)?,
                cam2: ld.lin("camera_embedding.linear_2", true)?,
            })
        } else {
            None
        };
        let class = match (cfg.kind, cfg.class_input) {
            (UNetKind::Multiview, Some(_)) => Some((
                ld.lin("class_embedding.linear_1", true)?,
                ld.lin("class_embedding.linear_2", true)?,
            )),
            _ => None,
        };
        let out = match role {
            UNetRole::Full => Some((
                ld.group_norm("conv_norm_out", boc[0])?,
                ld.conv("conv_out", cfg.out_channels, boc[0], 3)?,
            )),
            UNetRole::Reference => None,
        };
        Ok(Net {
            conv_in: ld.conv("conv_in", boc[0], cfg.in_channels, 3)?,
            time1: ld.lin("time_embedding.linear_1", true)?,
            time2: ld.lin("time_embedding.linear_2", true)?,
            class,
            downs,
            mid,
            pose,
            ups,
            out,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &UNetConfig {
        &self.cfg
    }

    /// Device bytes the weights occupy.
    pub fn weight_bytes(&self) -> u64 {
        self.weight_bytes
    }

    fn tensor(&self, b: &Arc<Budget>, name: &str, shape: &[usize]) -> Result<Tensor> {
        Tensor::new(&self.gpu, b, name, shape)
    }

    /// Checks the input against the config, naming the offending value.
    fn check_input(&self, x: &UNetInput<'_>, mode: &RefMode<'_>) -> Result<()> {
        let c = &self.cfg;
        let [n, ch, h, w] = x.shape;
        let f = c.downscale();
        if n == 0 || ch != c.in_channels || h == 0 || w == 0 || h % f != 0 || w % f != 0 {
            return Err(Error::invalid(format!(
                "UNet input shape {:?}: expected [n >= 1, {}, h, w] with h and w positive multiples of {f}",
                x.shape, c.in_channels
            )));
        }
        let check = |what: &str, data: &[f32], want: usize| -> Result<()> {
            if data.len() != want {
                return Err(Error::invalid(format!(
                    "UNet {what}: {} values, expected {want}",
                    data.len()
                )));
            }
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(Error::invalid(format!(
                    "UNet {what}: value {} at index {i} is not finite",
                    data[i]
                )));
            }
            Ok(())
        };
        check("sample", x.sample, n * ch * h * w)?;
        if x.context_len == 0 {
            return Err(Error::invalid("UNet context: no tokens (context_len 0)"));
        }
        check(
            "context",
            x.context,
            n * x.context_len * c.cross_attention_dim,
        )?;
        if !x.timestep.is_finite() || x.timestep < 0.0 {
            return Err(Error::invalid(format!(
                "UNet timestep {}: expected a finite value >= 0",
                x.timestep
            )));
        }
        match (c.kind, x.class_labels) {
            (UNetKind::Multiview, Some(l)) => {
                check("class labels", l, n * c.class_input.unwrap_or(0))?;
                let groups = 2 * c.num_views;
                if n % groups != 0 {
                    return Err(Error::invalid(format!(
                        "multi-view UNet batch of {n} rows: expected a multiple of {groups} (normal and \
                         colour halves of {} views each)",
                        c.num_views
                    )));
                }
            }
            (UNetKind::Multiview, None) => return Err(Error::invalid(
                "the multi-view UNet needs class labels (noised image embeddings + level one-hot)",
            )),
            (UNetKind::Canonical, Some(_)) => {
                return Err(Error::invalid(
                    "the canonicalization UNet runs without class labels",
                ))
            }
            (UNetKind::Canonical, None) => {}
        }
        match (mode, c.kind, self.role) {
            (RefMode::None, _, UNetRole::Full) => {}
            (RefMode::Write, UNetKind::Canonical, UNetRole::Reference) => {}
            (RefMode::Read(r), UNetKind::Canonical, UNetRole::Full) => {
                let want = self.reference_count();
                if r.len() != want {
                    return Err(Error::invalid(format!(
                        "reference attention: {} stored tensors, this UNet has {want} transformers",
                        r.len()
                    )));
                }
            }
            _ => {
                return Err(Error::invalid(
                    "reference mode does not fit this UNet: the reference UNet writes, a full canonical \
                     UNet reads, and the multi-view UNet uses neither",
                ))
            }
        }
        Ok(())
    }

    /// Transformers in forward order (the entries of the reference dictionary).
    pub fn reference_count(&self) -> usize {
        let n = &self.net;
        n.downs.iter().map(|l| l.attns.len()).sum::<usize>()
            + 1
            + n.ups.iter().map(|l| l.attns.len()).sum::<usize>()
    }

    /// Runs the network on `x` with `mode`. With `trace`, records the intermediates under the golden names
    /// (`unet_*`, or `ref_*` for the reference UNet).
    pub fn forward(
        &self,
        x: &UNetInput<'_>,
        mode: &RefMode<'_>,
        trace: Option<&mut Trace>,
    ) -> Result<UNetOutput> {
        self.forward_timed(x, mode, trace, &mut ForwardStats::default())
    }

    /// [`UNet::forward`], adding the GPU time per kernel to `stats`, per block (the stages named at
    /// [`STAGE`]).
    pub fn forward_timed(
        &self,
        x: &UNetInput<'_>,
        mode: &RefMode<'_>,
        trace: Option<&mut Trace>,
        stats: &mut ForwardStats,
    ) -> Result<UNetOutput> {
        self.check_input(x, mode)?;
        let cfg = &self.cfg;
        let [n, cin, h, w] = x.shape;
        let mut progress = |_: f32| true;
        let mut run = Run {
            trace,
            progress: &mut progress,
            stats,
            done: 0.0,
            steps: 1.0,
        };
        let gpu = &self.gpu;
        let b = Budget::new(u64::MAX);
        let prefix = match self.role {
            UNetRole::Full => "unet",
            UNetRole::Reference => "ref",
        };
        let mut ctx = Ctx {
            ones: Tensor::from_slice(gpu, &b, "unet ones", &[h * w], &vec![1.0; h * w])?,
            context: Tensor::from_slice(
                gpu,
                &b,
                "unet context",
                &[n * x.context_len, cfg.cross_attention_dim],
                x.context,
            )?,
            context_len: x.context_len,
            mode,
            stored: Vec::new(),
            next_ref: 0,
            prefix,
            stage: STAGE_CONV_IN,
            b,
        };
        let b = ctx.b.clone();
        let td = cfg.time_dim();
        let c0 = cfg.block_out_channels[0];
        let sample = Tensor::from_slice(gpu, &b, "unet sample", &[n, cin, h, w], x.sample)?;
        // Embeddings: emb = time_embedding(t_emb) (+ class_embedding(labels)).
        let t = Tensor::from_slice(gpu, &b, "unet timesteps", &[n], &vec![x.timestep; n])?;
        let t_emb = self.tensor(&b, "unet t_emb", &[n, c0])?;
        let hidden = self.tensor(&b, "unet emb hidden", &[n, td])?;
        let emb = self.tensor(&b, "unet emb", &[n, td])?;
        let labels = match x.class_labels {
            Some(l) => Some(Tensor::from_slice(
                gpu,
                &b,
                "unet class labels",
                &[n, l.len() / n],
                l,
            )?),
            None => None,
        };
        let class_emb = self.tensor(&b, "unet class emb", &[n, td])?;
        {
            let mut rec = gpu.record("unet embeddings");
            let e = TimestepEmbedding::unet(c0, cfg.flip_sin_to_cos, cfg.freq_shift);
            timestep_embedding(&mut rec, &t, &e, &t_emb)?;
            self.net
                .time1
                .record(&mut rec, &t_emb, Act::Silu, &hidden)?;
            self.net.time2.record(&mut rec, &hidden, Act::None, &emb)?;
            if let (Some((c1, c2)), Some(l)) = (&self.net.class, &labels) {
                let ch = self.tensor(&b, "unet class hidden", &[n, td])?;
                c1.record(&mut rec, l, Act::Silu, &ch)?;
                c2.record(&mut rec, &ch, Act::None, &class_emb)?;
                run.submit(STAGE_EMBED, rec)?;
                run.trace(&format!("{prefix}_time_emb"), &[n, td], &emb)?;
                run.trace(&format!("{prefix}_class_emb"), &[n, td], &class_emb)?;
                let mut rec = gpu.record("unet emb sum");
                add(&mut rec, &emb, &class_emb, &emb)?;
                run.submit(STAGE_EMBED, rec)?;
            } else {
                run.submit(STAGE_EMBED, rec)?;
                run.trace(&format!("{prefix}_time_emb"), &[n, td], &emb)?;
            }
        }
        run.trace(&format!("{prefix}_t_sinusoid"), &[n, c0], &t_emb)?;
        if labels.is_some() {
            run.trace(&format!("{prefix}_emb_down"), &[n, td], &emb)?;
        }
        let emb_act = self.tensor(&b, "unet SiLU(emb)", &[n, td])?;
        {
            let mut rec = gpu.record("unet emb act");
            unary(&mut rec, &emb, Act::Silu, &emb_act)?;
            run.submit(STAGE_EMBED, rec)?;
        }
        drop((t, t_emb, hidden, labels, class_emb));

        let mut sz = Size { n, h, w };
        let mut hcur = Rc::new(self.conv(&ctx, &mut run, &sample, &self.net.conv_in, sz, 1)?);
        run.trace(&format!("{prefix}_conv_in"), &hcur.shape.clone(), &hcur)?;
        drop(sample);
        // Every block writes a new tensor, so a skip is the hidden state itself, shared.
        let mut skips: Vec<Rc<Tensor>> = vec![hcur.clone()];
        for (i, level) in self.net.downs.iter().enumerate() {
            ctx.stage = STAGE_DOWN.get(i).copied().unwrap_or(STAGE);
            let mut res = 0;
            for (j, r) in level.resnets.iter().enumerate() {
                hcur = Rc::new(self.resnet(&ctx, &mut run, &hcur, r, &emb_act, sz)?);
                if let Some(tr) = level.attns.get(j) {
                    hcur = Rc::new(self.transformer_full(&mut ctx, &mut run, &hcur, tr, sz)?);
                }
                run.trace(
                    &format!("{prefix}_down{i}_res{res}"),
                    &hcur.shape.clone(),
                    &hcur,
                )?;
                res += 1;
                skips.push(hcur.clone());
            }
            if let Some(d) = &level.sampler {
                hcur = Rc::new(self.conv(&ctx, &mut run, &hcur, d, sz, 2)?);
                sz.h = hcur.shape[2];
                sz.w = hcur.shape[3];
                run.trace(
                    &format!("{prefix}_down{i}_res{res}"),
                    &hcur.shape.clone(),
                    &hcur,
                )?;
                skips.push(hcur.clone());
            }
            run.trace(&format!("{prefix}_down{i}_out"), &hcur.shape.clone(), &hcur)?;
        }
        ctx.stage = STAGE_MID;
        let (r0, mt, r1) = &self.net.mid;
        hcur = Rc::new(self.resnet(&ctx, &mut run, &hcur, r0, &emb_act, sz)?);
        hcur = Rc::new(self.transformer_full(&mut ctx, &mut run, &hcur, mt, sz)?);
        hcur = Rc::new(self.resnet(&ctx, &mut run, &hcur, r1, &emb_act, sz)?);
        run.trace(&format!("{prefix}_mid"), &hcur.shape.clone(), &hcur)?;

        let mut pose_out = Vec::new();
        let emb_up_act = match &self.net.pose {
            Some(p) => {
                let (pose, emb_up) = self.pose(&b, &mut run, p, &hcur, &emb, sz)?;
                pose_out = pose;
                let a = self.tensor(&b, "unet SiLU(emb up)", &[n, td])?;
                let mut rec = gpu.record("unet emb up act");
                unary(&mut rec, &emb_up, Act::Silu, &a)?;
                run.submit(STAGE_POSE, rec)?;
                Some(a)
            }
            None => None,
        };
        let emb_up = emb_up_act.as_ref().unwrap_or(&emb_act);

        for (i, level) in self.net.ups.iter().enumerate() {
            ctx.stage = STAGE_UP.get(i).copied().unwrap_or(STAGE);
            for (j, r) in level.resnets.iter().enumerate() {
                let skip = skips.pop().ok_or_else(|| {
                    Error::internal(format!("up block {i}: the skip stack is empty"))
                })?;
                let cat = self.concat_channels(&ctx, &mut run, &hcur, &skip, sz)?;
                drop(skip);
                hcur = Rc::new(self.resnet(&ctx, &mut run, &cat, r, emb_up, sz)?);
                if let Some(tr) = level.attns.get(j) {
                    match self.transformer(&mut ctx, &mut run, &hcur, tr, sz)? {
                        Some(t) => hcur = Rc::new(t),
                        None => {
                            // The reference UNet is done: every LN1 input is stored.
                            return Ok(UNetOutput {
                                sample: Vec::new(),
                                pose: pose_out,
                                reference: ctx.stored,
                            });
                        }
                    }
                }
            }
            if let Some(u) = &level.sampler {
                let up = self.tensor(
                    &b,
                    "unet upsampled",
                    &[n, hcur.shape[1], 2 * sz.h, 2 * sz.w],
                )?;
                let mut rec = gpu.record("unet upsample");
                upsample_nearest(&mut rec, &hcur, &up)?;
                run.submit(ctx.stage, rec)?;
                sz.h *= 2;
                sz.w *= 2;
                hcur = Rc::new(self.conv(&ctx, &mut run, &up, u, sz, 1)?);
            }
            run.trace(&format!("{prefix}_up{i}"), &hcur.shape.clone(), &hcur)?;
        }
        let Some((norm_out, conv_out)) = &self.net.out else {
            return Err(Error::internal(
                "the reference UNet reached its output without stopping",
            ));
        };
        let g = self.tensor(&b, "unet norm out", &hcur.shape)?;
        let out = self.tensor(&b, "unet out", &[n, cfg.out_channels, sz.h, sz.w])?;
        {
            let mut rec = gpu.record("unet out");
            group_norm(
                &mut rec,
                &hcur,
                &norm_out.gamma,
                &norm_out.beta,
                cfg.norm_num_groups,
                cfg.norm_eps,
                false,
                &g,
            )?;
            run.submit(STAGE_OUT, rec)?;
        }
        run.trace(&format!("{prefix}_conv_norm_out"), &g.shape.clone(), &g)?;
        {
            let mut rec = gpu.record("unet out conv");
            unary(&mut rec, &g, Act::Silu, &g)?;
            conv2d(
                &mut rec,
                &g,
                &conv_out.w,
                Some(&conv_out.b),
                None,
                &conv_out.same(n, sz.h, sz.w),
                &out,
            )?;
            run.submit(STAGE_OUT, rec)?;
        }
        let sample = out.to_vec()?;
        if let Some(tr) = run.trace.as_deref_mut() {
            tr.record(
                format!("{prefix}_conv_out"),
                &[n, cfg.out_channels, sz.h, sz.w],
                &sample,
            );
        }
        Ok(UNetOutput {
            sample,
            pose: pose_out,
            reference: ctx.stored,
        })
    }

    /// A 3x3 conv with padding 1 at `stride` (1 keeps the size; 2 is the Downsample2D of padding 1).
    fn conv(
        &self,
        ctx: &Ctx<'_>,
        run: &mut Run<'_>,
        x: &Tensor,
        c: &Conv<Tensor>,
        sz: Size,
        stride: usize,
    ) -> Result<Tensor> {
        let s = c.shape(sz.n, sz.h, sz.w, stride, [c.k / 2; 4]);
        let (oh, ow) = s.out_size().ok_or_else(|| {
            Error::internal(format!("UNet conv {s:?}: input smaller than the kernel"))
        })?;
        let out = self.tensor(&ctx.b, "unet conv out", &[sz.n, c.cout, oh, ow])?;
        let mut rec = self.gpu.record("unet conv");
        conv2d(&mut rec, x, &c.w, Some(&c.b), None, &s, &out)?;
        run.submit(ctx.stage, rec)?;
        Ok(out)
    }

    /// `cat([h, skip], dim=1)` of two NCHW tensors.
    fn concat_channels(
        &self,
        ctx: &Ctx<'_>,
        run: &mut Run<'_>,
        h: &Tensor,
        skip: &Tensor,
        sz: Size,
    ) -> Result<Tensor> {
        let (c1, c2, hw) = (h.shape[1], skip.shape[1], sz.hw());
        let out = self.tensor(&ctx.b, "unet cat", &[sz.n, c1 + c2, sz.h, sz.w])?;
        let mut rec = self.gpu.record("unet cat");
        for (t, c, at) in [(h, c1, 0), (skip, c2, c1 * hw)] {
            let l = CopyLayout {
                extent: [1, 1, sz.n, c * hw],
                src_stride: [0, 0, c * hw],
                src_off: 0,
                dst_stride: [0, 0, (c1 + c2) * hw],
                dst_off: at,
            };
            strided_copy(&mut rec, t, &out, &l)?;
        }
        run.submit(ctx.stage, rec)?;
        Ok(out)
    }

    /// GroupNorm + SiLU with the resnets' groups and epsilon.
    fn resnet_norm<'a>(
        &self,
        rec: &mut Recorder<'a>,
        x: &'a Tensor,
        n: &'a Norm<Tensor>,
        out: &'a Tensor,
    ) -> Result<()> {
        let cfg = &self.cfg;
        group_norm(
            rec,
            x,
            &n.gamma,
            &n.beta,
            cfg.norm_num_groups,
            cfg.norm_eps,
            true,
            out,
        )
    }

    /// ResnetBlock2D with the time embedding `emb_act = SiLU(emb)`.
    fn resnet(
        &self,
        ctx: &Ctx<'_>,
        run: &mut Run<'_>,
        x: &Tensor,
        r: &Resnet,
        emb_act: &Tensor,
        sz: Size,
    ) -> Result<Tensor> {
        let b = &ctx.b;
        let (cin, cout) = (r.conv1.cin, r.conv1.cout);
        let shape = [sz.n, cout, sz.h, sz.w];
        let g1 = self.tensor(b, "resnet norm1", &[sz.n, cin, sz.h, sz.w])?;
        let h1 = self.tensor(b, "resnet conv1", &shape)?;
        let tp = self.tensor(b, "resnet time proj", &[sz.n, cout])?;
        let g2 = self.tensor(b, "resnet norm2", &shape)?;
        let sc = match &r.shortcut {
            Some(_) => Some(self.tensor(b, "resnet shortcut", &shape)?),
            None => None,
        };
        let out = self.tensor(b, "resnet out", &shape)?;
        let mut rec = self.gpu.record("unet resnet");
        self.resnet_norm(&mut rec, x, &r.norm1, &g1)?;
        conv2d(
            &mut rec,
            &g1,
            &r.conv1.w,
            Some(&r.conv1.b),
            None,
            &r.conv1.same(sz.n, sz.h, sz.w),
            &h1,
        )?;
        r.temb.record(&mut rec, emb_act, Act::None, &tp)?;
        // h1[n, c, :] += tp[n, c]: a k = 1 product with a row of ones, accumulated in place.
        record_matmul_strided(
            &mut rec,
            &tp.buf,
            &ctx.ones.buf,
            None,
            Residual::InPlace,
            Act::None,
            &h1.buf,
            &MatmulLayout::dense(sz.n * cout, 1, sz.hw()),
        )?;
        self.resnet_norm(&mut rec, &h1, &r.norm2, &g2)?;
        let shortcut = r.shortcut.as_ref().zip(sc.as_ref());
        record_resnet_out(
            &mut rec,
            x,
            &g2,
            &r.conv2,
            shortcut,
            [sz.n, sz.h, sz.w],
            &out,
        )?;
        run.submit(ctx.stage, rec)?;
        Ok(out)
    }

    /// [`UNet::transformer`] where stopping early is a bug.
    fn transformer_full(
        &self,
        ctx: &mut Ctx<'_>,
        run: &mut Run<'_>,
        x: &Tensor,
        tr: &Transformer,
        sz: Size,
    ) -> Result<Tensor> {
        self.transformer(ctx, run, x, tr, sz)?
            .ok_or_else(|| Error::internal(format!("{}: the transformer stopped early", tr.key)))
    }

    /// Records `out = attention(q, kv)` where `kv` packs k|v per row (`[.., 2C]`).
    #[allow(clippy::too_many_arguments)]
    fn attend<'a>(
        rec: &mut Recorder<'a>,
        q: &'a Tensor,
        kv: &'a Tensor,
        batch: usize,
        lq: usize,
        lk: usize,
        heads: usize,
        c: usize,
        out: &'a Tensor,
    ) -> Result<()> {
        let shape = AttnShape {
            batch,
            heads,
            lq,
            lk,
            head_dim: c / heads,
            q_stride: c,
            kv_stride: 2 * c,
            mask: AttnMask::None,
        };
        record_attention(rec, q, kv, kv, &shape, 0, 0, c, out)
    }

    /// Transformer2D with its single block on `x` `[n, C, h, w]`. Returns `None` when the reference UNet
    /// stops (its last transformer: `LN1 x` stored, nothing else computed).
    fn transformer(
        &self,
        ctx: &mut Ctx<'_>,
        run: &mut Run<'_>,
        x: &Tensor,
        tr: &Transformer,
        sz: Size,
    ) -> Result<Option<Tensor>> {
        let cfg = &self.cfg;
        let gpu = &self.gpu;
        let b = ctx.b.clone();
        let stage = ctx.stage;
        let c = tr.proj_in.cout;
        let heads = tr.heads;
        let (n, hw) = (sz.n, sz.hw());
        let rows = n * hw;
        let traced = tr.key == TRACED_TRANSFORMER && run.trace.is_some();
        let p = ctx.prefix;
        let name = |s: &str| format!("{p}_tr_{s}");
        let tok = [n, hw, c];
        let g = self.tensor(&b, "tr groupnorm", &x.shape)?;
        let t = self.tensor(&b, "tr tokens", &tok)?;
        let ln1 = self.tensor(&b, "tr norm1", &tok)?;
        {
            let mut rec = gpu.record("unet transformer in");
            group_norm(
                &mut rec,
                x,
                &tr.norm.gamma,
                &tr.norm.beta,
                cfg.norm_num_groups,
                TRANSFORMER_GN_EPS,
                false,
                &g,
            )?;
            let to_tokens = Conv2dShape {
                out_nhwc: true,
                ..tr.proj_in.same(n, sz.h, sz.w)
            };
            conv2d(
                &mut rec,
                &g,
                &tr.proj_in.w,
                Some(&tr.proj_in.b),
                None,
                &to_tokens,
                &t,
            )?;
            tr.norm1.record(&mut rec, &t, None, &ln1)?;
            run.submit(stage, rec)?;
        }
        if traced {
            run.trace(&name("input"), &x.shape.clone(), x)?;
            run.trace(&name("groupnorm"), &g.shape.clone(), &g)?;
            run.trace(&name("proj_in"), &tok, &t)?;
            run.trace(&name("norm1"), &tok, &ln1)?;
        }
        drop(g);
        let Some(tail) = &tr.tail else {
            ctx.stored.push(ln1);
            return Ok(None);
        };
        let att = self.tensor(&b, "tr attention", &tok)?;
        let tmp = self.tensor(&b, "tr sub-block out", &tok)?;
        let q = self.tensor(&b, "tr q", &tok)?;
        let kv = self.tensor(&b, "tr kv", &[n, hw, 2 * c])?;
        // attn1: joint (multi-view), reference (canonical main UNet reading), or plain self-attention.
        let attn1_name = {
            let mut rec = gpu.record("unet attn1");
            tail.attn1.q.record(&mut rec, &ln1, Act::None, &q)?;
            let what = match (cfg.kind, ctx.mode) {
                (UNetKind::Multiview, _) => {
                    // Row r of the first half and row r of the second attend over their 2hw tokens.
                    let half = n / 2;
                    let qj = self.tensor(&b, "tr joint q", &tok)?;
                    let kvj = self.tensor(&b, "tr joint kv", &[n, hw, 2 * c])?;
                    let attj = self.tensor(&b, "tr joint attention", &tok)?;
                    tail.attn1.kv.record(&mut rec, &ln1, Act::None, &kv)?;
                    strided_copy(
                        &mut rec,
                        &q,
                        &qj,
                        &CopyLayout::swap_middle(1, 2, half, hw * c),
                    )?;
                    strided_copy(
                        &mut rec,
                        &kv,
                        &kvj,
                        &CopyLayout::swap_middle(1, 2, half, hw * 2 * c),
                    )?;
                    Self::attend(&mut rec, &qj, &kvj, half, 2 * hw, 2 * hw, heads, c, &attj)?;
                    strided_copy(
                        &mut rec,
                        &attj,
                        &att,
                        &CopyLayout::swap_middle(1, half, 2, hw * c),
                    )?;
                    run.submit(stage, rec)?;
                    "attn1_joint"
                }
                (UNetKind::Canonical, RefMode::Read(refs)) => {
                    let r = refs.get(ctx.next_ref).ok_or_else(|| {
                        Error::internal(format!("{}: no reference tensor left", tr.key))
                    })?;
                    ctx.next_ref += 1;
                    if r.shape != tok {
                        return Err(Error::invalid(format!(
                            "{}: reference tokens {:?}, expected {tok:?}",
                            tr.key, r.shape
                        )));
                    }
                    // Keys and values over cat(LN1 x, reference) along the tokens, per row.
                    let kvin = self.tensor(&b, "tr reference kv input", &[n, 2 * hw, c])?;
                    let kv2 = self.tensor(&b, "tr reference kv", &[n, 2 * hw, 2 * c])?;
                    for (src, at) in [(&ln1, 0), (r, hw * c)] {
                        let l = CopyLayout {
                            extent: [1, 1, n, hw * c],
                            src_stride: [0, 0, hw * c],
                            src_off: 0,
                            dst_stride: [0, 0, 2 * hw * c],
                            dst_off: at,
                        };
                        strided_copy(&mut rec, src, &kvin, &l)?;
                    }
                    tail.attn1.kv.record(&mut rec, &kvin, Act::None, &kv2)?;
                    Self::attend(&mut rec, &q, &kv2, n, hw, 2 * hw, heads, c, &att)?;
                    run.submit(stage, rec)?;
                    "attn1_ref"
                }
                (UNetKind::Canonical, _) => {
                    tail.attn1.kv.record(&mut rec, &ln1, Act::None, &kv)?;
                    Self::attend(&mut rec, &q, &kv, n, hw, hw, heads, c, &att)?;
                    run.submit(stage, rec)?;
                    "attn1_self"
                }
            };
            what
        };
        self.out_residual(run, stage, &tail.attn1.out, &att, &tmp, &t)?;
        if traced {
            run.trace(&name(attn1_name), &tok, &tmp)?;
        }
        let ln = self.tensor(&b, "tr norm", &tok)?;
        if let Some((norm_mv, mv)) = &tail.mv {
            // Row-wise multi-view attention: (b v) (h w) c -> (b h) (v w) c, attention, and back.
            let v = cfg.num_views;
            let groups = n / v;
            let (hh, ww) = (sz.h, sz.w);
            let qr = self.tensor(&b, "tr row-wise q", &tok)?;
            let kvr = self.tensor(&b, "tr row-wise kv", &[n, hw, 2 * c])?;
            let attr = self.tensor(&b, "tr row-wise attention", &tok)?;
            let mut rec = gpu.record("unet attn_mv");
            norm_mv.record(&mut rec, &t, None, &ln)?;
            mv.q.record(&mut rec, &ln, Act::None, &q)?;
            mv.kv.record(&mut rec, &ln, Act::None, &kv)?;
            strided_copy(
                &mut rec,
                &q,
                &qr,
                &CopyLayout::swap_middle(groups, v, hh, ww * c),
            )?;
            strided_copy(
                &mut rec,
                &kv,
                &kvr,
                &CopyLayout::swap_middle(groups, v, hh, ww * 2 * c),
            )?;
            Self::attend(
                &mut rec,
                &qr,
                &kvr,
                groups * hh,
                v * ww,
                v * ww,
                heads,
                c,
                &attr,
            )?;
            strided_copy(
                &mut rec,
                &attr,
                &att,
                &CopyLayout::swap_middle(groups, hh, v, ww * c),
            )?;
            run.submit(stage, rec)?;
            if traced {
                run.trace(&name("norm_mv"), &tok, &ln)?;
            }
            self.out_residual(run, stage, &mv.out, &att, &tmp, &t)?;
            if traced {
                run.trace(&name("attn_mv_rowwise"), &tok, &tmp)?;
            }
        }
        {
            // Cross-attention to the context tokens.
            let l = ctx.context_len;
            let kvc = self.tensor(&b, "tr context kv", &[n * l, 2 * c])?;
            let mut rec = gpu.record("unet attn2");
            tail.norm2.record(&mut rec, &t, None, &ln)?;
            tail.attn2.q.record(&mut rec, &ln, Act::None, &q)?;
            tail.attn2
                .kv
                .record(&mut rec, &ctx.context, Act::None, &kvc)?;
            Self::attend(&mut rec, &q, &kvc, n, hw, l, heads, c, &att)?;
            run.submit(stage, rec)?;
            if traced {
                run.trace(&name("norm2"), &tok, &ln)?;
            }
            self.out_residual(run, stage, &tail.attn2.out, &att, &tmp, &t)?;
            if traced {
                run.trace(&name("attn2_cross"), &tok, &tmp)?;
            }
        }
        drop((q, kv, att));
        {
            // GEGLU feed-forward.
            let f1 = self.tensor(&b, "tr ff proj", &[rows, 8 * c])?;
            let gg = self.tensor(&b, "tr ff geglu", &[rows, 4 * c])?;
            let mut rec = gpu.record("unet ff");
            tail.norm3.record(&mut rec, &t, None, &ln)?;
            tail.ff1.record(&mut rec, &ln, Act::None, &f1)?;
            geglu(&mut rec, &f1, &gg)?;
            run.submit(stage, rec)?;
            if traced {
                run.trace(&name("norm3"), &tok, &ln)?;
            }
            self.out_residual(run, stage, &tail.ff2, &gg, &tmp, &t)?;
            if traced {
                run.trace(&name("ff"), &tok, &tmp)?;
                run.trace(&name("block_out"), &tok, &t)?;
            }
        }
        let out = self.tensor(&b, "tr out", &x.shape)?;
        {
            let mut rec = gpu.record("unet transformer out");
            let from_tokens = Conv2dShape {
                in_nhwc: true,
                ..tail.proj_out.same(n, sz.h, sz.w)
            };
            conv2d(
                &mut rec,
                &t,
                &tail.proj_out.w,
                Some(&tail.proj_out.b),
                Some(x),
                &from_tokens,
                &out,
            )?;
            run.submit(stage, rec)?;
        }
        if traced {
            run.trace(&name("out"), &out.shape.clone(), &out)?;
        }
        if matches!(ctx.mode, RefMode::Write) {
            ctx.stored.push(ln1);
        }
        Ok(Some(out))
    }

    /// `tmp = lin(x)`, then `t += tmp` (the sub-block's output before and after its residual).
    fn out_residual(
        &self,
        run: &mut Run<'_>,
        stage: &'static str,
        lin: &DevLinear,
        x: &Tensor,
        tmp: &Tensor,
        t: &Tensor,
    ) -> Result<()> {
        let mut rec = self.gpu.record("unet sub-block out");
        lin.record(&mut rec, x, Act::None, tmp)?;
        add(&mut rec, t, tmp, t)?;
        run.submit(stage, rec)
    }

    /// The pose regressors and camera embedding between the mid and up blocks. Returns the pose
    /// `[objects, 2]` (elevation, focal) and `emb_up = emb + camera embedding per row`.
    fn pose(
        &self,
        b: &Arc<Budget>,
        run: &mut Run<'_>,
        p: &Pose,
        mid: &Tensor,
        emb: &Tensor,
        sz: Size,
    ) -> Result<(Vec<f32>, Tensor)> {
        let gpu = &self.gpu;
        let (n, c, hw) = (sz.n, mid.shape[1], sz.hw());
        let v = self.cfg.num_views;
        let half = n / 2;
        let objects = half / v;
        let td = self.cfg.time_dim();
        let mean_w = Tensor::from_slice(
            gpu,
            b,
            "unet pool weights",
            &[1, hw],
            &vec![1.0 / hw as f32; hw],
        )?;
        let pool = self.tensor(b, "unet regress pool", &[n, c])?;
        let rin = self.tensor(b, "unet regress input", &[half, 2 * c])?;
        {
            let mut rec = gpu.record("unet regress pool");
            record_matmul_strided(
                &mut rec,
                &mid.buf,
                &mean_w.buf,
                None,
                Residual::None,
                Act::None,
                &pool.buf,
                &MatmulLayout::dense(n * c, hw, 1),
            )?;
            strided_copy(
                &mut rec,
                &pool,
                &rin,
                &CopyLayout::swap_middle(1, 2, half, c),
            )?;
            run.submit(STAGE_POSE, rec)?;
        }
        run.trace("unet_regress_pool", &[n, c], &pool)?;
        run.trace("unet_regress_input", &[half, 2 * c], &rin)?;
        let mut preds = Vec::new();
        for (r, what) in [(&p.elevation, "elevation"), (&p.focal, "focal")] {
            let width = r.lin_in.out;
            let h = self.tensor(b, "regressor hidden", &[half, width])?;
            let a = self.tensor(b, "regressor inner", &[half, width])?;
            let t = self.tensor(b, "regressor sum", &[half, width])?;
            let out = self.tensor(b, "regressor out", &[half, 1])?;
            let mut rec = gpu.record("unet regressor");
            r.lin_in.record(&mut rec, &rin, Act::Silu, &h)?;
            for (l1, l2) in &r.blocks {
                // h = SiLU(h + linear2(SiLU(linear1 h))).
                l1.record(&mut rec, &h, Act::Silu, &a)?;
                crate::kernels::matmul::record_matmul(
                    &mut rec,
                    &a,
                    &l2.w,
                    l2.b.as_ref(),
                    Some(&h),
                    Act::None,
                    &t,
                )?;
                unary(&mut rec, &t, Act::Silu, &h)?;
            }
            r.lin_out.record(&mut rec, &h, Act::None, &out)?;
            run.submit(STAGE_POSE, rec)?;
            run.trace(&format!("unet_{what}_pred_per_view"), &[half, 1], &out)?;
            preds.push(out.to_vec()?);
        }
        // Mean over the views of each object, in f32 as torch sums them.
        let mut pose = vec![0f32; objects * 2];
        for o in 0..objects {
            for (k, pr) in preds.iter().enumerate() {
                let s: f32 = pr[o * v..(o + 1) * v].iter().sum();
                pose[o * 2 + k] = s / v as f32;
            }
        }
        let mut sincos = vec![0f32; objects * 4];
        for o in 0..objects {
            for k in 0..2 {
                sincos[o * 4 + k] = pose[o * 2 + k].sin();
                sincos[o * 4 + 2 + k] = pose[o * 2 + k].cos();
            }
        }
        if let Some(tr) = run.trace.as_deref_mut() {
            tr.record("unet_pose_sincos", &[objects, 4], &sincos);
        }
        let sc = Tensor::from_slice(gpu, b, "unet pose sincos", &[objects, 4], &sincos)?;
        let ph = self.tensor(b, "unet camera hidden", &[objects, td])?;
        let pe = self.tensor(b, "unet pose emb", &[objects, td])?;
        let emb_up = self.tensor(b, "unet emb up", &[n, td])?;
        {
            let mut rec = gpu.record("unet camera embedding");
            p.cam1.record(&mut rec, &sc, Act::Silu, &ph)?;
            p.cam2.record(&mut rec, &ph, Act::None, &pe)?;
            // Row i of each half takes object (i mod n/2) / views: repeat_interleave, then cat([pe, pe]).
            let l = CopyLayout {
                extent: [2, objects, v, td],
                src_stride: [0, td, 0],
                src_off: 0,
                dst_stride: [half * td, v * td, td],
                dst_off: 0,
            };
            strided_copy(&mut rec, &pe, &emb_up, &l)?;
            add(&mut rec, &emb_up, emb, &emb_up)?;
            run.submit(STAGE_POSE, rec)?;
        }
        run.trace("unet_pose_emb", &[objects, td], &pe)?;
        run.trace("unet_emb_up", &[n, td], &emb_up)?;
        Ok((pose, emb_up))
    }
}
