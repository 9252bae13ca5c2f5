//! The configuration of StdGEN's `UNetMV2DConditionModel` (`unet/config.json`, `ref_unet/config.json`) and the
//! state-dict layout it implies.
//!
//! Two variants exist, told apart by the config:
//! - **multi-view** (`selfattn_block: "self_rowwise"`, `mvcd_attention: true`): every transformer block runs
//!   joint colour/normal self-attention (`attn1`), row-wise multi-view attention (`norm_mv`/`attn_mv`),
//!   cross-attention and GEGLU; a projection class embedding; elevation and focal regressors after the mid
//!   block and a camera embedding added for the up blocks.
//! - **canonical** (`num_views: 1`, no joint or cross-domain attention): the SD2-style blocks whose `attn1`
//!   is plain self-attention or reference attention (the canonicalization main and reference UNets). Its
//!   class and camera embeddings exist in the checkpoint but are unused at inference.
//!
//! Options the released checkpoints do not use are refused by name rather than silently mis-run.

use crate::error::{Error, Result};
use serde_json::Value;
use std::path::Path;

/// Which UNet this config describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UNetKind {
    /// The multi-view UNet (joint + row-wise attention, class embedding, pose regressors).
    Multiview,
    /// The canonicalization UNets (self or reference attention; no class input at inference).
    Canonical,
}

/// The fields of a `UNetMV2DConditionModel` config that shape the network.
#[derive(Debug, Clone, PartialEq)]
pub struct UNetConfig {
    /// Which variant.
    pub kind: UNetKind,
    /// Input channels (multi-view: 8 = latents + image latents).
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Channels per level.
    pub block_out_channels: Vec<usize>,
    /// Resnets per down block (up blocks have one more).
    pub layers_per_block: usize,
    /// Heads per level (the config's `attention_head_dim`, which diffusers uses as the head count).
    pub heads: Vec<usize>,
    /// Width of the cross-attention context tokens.
    pub cross_attention_dim: usize,
    /// Groups of every GroupNorm.
    pub norm_num_groups: usize,
    /// Epsilon of the resnets' and the output's GroupNorms.
    pub norm_eps: f32,
    /// `cat(cos, sin)` timestep embedding.
    pub flip_sin_to_cos: bool,
    /// The timestep embedding's `downscale_freq_shift`.
    pub freq_shift: f32,
    /// Whether each down block has transformers (`CrossAttnDownBlockMV2D`) or not (`DownBlock2D`).
    pub down_attention: Vec<bool>,
    /// Whether each up block has transformers (`CrossAttnUpBlockMV2D`) or not (`UpBlock2D`).
    pub up_attention: Vec<bool>,
    /// Input width of the projection class embedding (`projection_class_embeddings_input_dim`).
    pub class_input: Option<usize>,
    /// Views per object (multi-view: 6).
    pub num_views: usize,
    /// Multi-view: input width of the camera embedding (`projection_camera_embeddings_input_dim`);
    /// canonical: `camera_input_dim` of the unused camera embedding.
    pub camera_input: Option<usize>,
    /// Residual blocks of each pose regressor (multi-view).
    pub num_regress_blocks: usize,
}

impl UNetConfig {
    /// Parses a `UNetMV2DConditionModel` config; `shown` names the file in errors.
    pub fn from_json(text: &str, shown: &str) -> Result<UNetConfig> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| Error::format(format!("{shown}: not valid JSON: {e}")))?;
        let bad = |key: &str, what: &str| {
            Error::format(format!(
                "{shown}: {key} = {}: {what}",
                v.get(key).unwrap_or(&Value::Null)
            ))
        };
        if v.get("_class_name").and_then(Value::as_str) != Some("UNetMV2DConditionModel") {
            return Err(bad("_class_name", "expected UNetMV2DConditionModel"));
        }
        let uint = |key: &str, default: Option<usize>| -> Result<usize> {
            match v.get(key) {
                None | Some(Value::Null) => {
                    default.ok_or_else(|| bad(key, "missing (a positive integer is required)"))
                }
                Some(x) => match x.as_u64() {
                    Some(n) if n > 0 && n <= 1 << 16 => Ok(n as usize),
                    _ => Err(bad(key, "expected a positive integer up to 65536")),
                },
            }
        };
        let flag = |key: &str, default: bool| -> Result<bool> {
            match v.get(key) {
                None | Some(Value::Null) => Ok(default),
                Some(Value::Bool(b)) => Ok(*b),
                Some(_) => Err(bad(key, "expected true or false")),
            }
        };
        let str_of = |key: &str| v.get(key).and_then(Value::as_str);
        // Options whose non-default values change the graph in ways StdGEN's checkpoints never use.
        let must_be_null = [
            "addition_embed_type",
            "encoder_hid_dim",
            "encoder_hid_dim_type",
            "time_cond_proj_dim",
            "time_embedding_act_fn",
            "timestep_post_act",
            "time_embedding_dim",
            "num_class_embeds",
            "mid_block_only_cross_attention",
            "cross_attention_norm",
            "num_attention_heads",
        ];
        for key in must_be_null {
            if v.get(key).is_some_and(|x| !x.is_null()) {
                return Err(bad(key, "must be null (not used by StdGEN's UNets)"));
            }
        }
        for (key, want) in [
            ("center_input_sample", false),
            ("only_cross_attention", false),
            ("dual_cross_attention", false),
            ("upcast_attention", false),
            ("class_embeddings_concat", false),
            ("resnet_skip_time_act", false),
        ] {
            if flag(key, want)? != want {
                return Err(bad(key, &format!("only {want} is supported")));
            }
        }
        if !flag("use_linear_projection", false)? {
            return Err(bad(
                "use_linear_projection",
                "only true (Linear proj_in/proj_out) is supported",
            ));
        }
        for (key, want) in [
            ("act_fn", "silu"),
            ("resnet_time_scale_shift", "default"),
            ("time_embedding_type", "positional"),
            ("mid_block_type", "UNetMidBlockMV2DCrossAttn"),
        ] {
            if v.get(key).is_some_and(|x| !x.is_null()) && str_of(key) != Some(want) {
                return Err(bad(key, &format!("only {want} is supported")));
            }
        }
        for key in ["conv_in_kernel", "conv_out_kernel"] {
            if uint(key, Some(3))? != 3 {
                return Err(bad(key, "only 3 is supported"));
            }
        }
        for key in ["resnet_out_scale_factor", "mid_block_scale_factor"] {
            match v.get(key) {
                None | Some(Value::Null) => {}
                Some(x) if x.as_f64() == Some(1.0) => {}
                Some(_) => return Err(bad(key, "only 1.0 is supported")),
            }
        }
        match v.get("transformer_layers_per_block") {
            None | Some(Value::Null) => {}
            Some(x) if x.as_u64() == Some(1) => {}
            Some(Value::Array(a)) if a.iter().all(|x| x.as_u64() == Some(1)) => {}
            Some(_) => {
                return Err(bad(
                    "transformer_layers_per_block",
                    "only one transformer block per attention is supported",
                ))
            }
        }
        let list = |key: &str| -> Result<Vec<usize>> {
            match v.get(key) {
                Some(Value::Array(a)) if !a.is_empty() && a.len() <= 8 => a
                    .iter()
                    .map(|x| match x.as_u64() {
                        Some(n) if n > 0 && n <= 1 << 16 => Ok(n as usize),
                        _ => Err(bad(key, "expected positive integers")),
                    })
                    .collect(),
                _ => Err(bad(key, "expected a list of 1 to 8 positive integers")),
            }
        };
        let block_out_channels = list("block_out_channels")?;
        let levels = block_out_channels.len();
        let heads = match v.get("attention_head_dim") {
            Some(Value::Array(_)) => list("attention_head_dim")?,
            Some(x) if x.as_u64().is_some() => vec![uint("attention_head_dim", None)?; levels],
            _ => return Err(bad("attention_head_dim", "expected heads per level")),
        };
        if heads.len() != levels {
            return Err(bad(
                "attention_head_dim",
                &format!("expected {levels} entries (one per block_out_channels entry)"),
            ));
        }
        let types = |key: &str, with: &str, without: &str| -> Result<Vec<bool>> {
            match v.get(key) {
                Some(Value::Array(a)) if a.len() == levels => a
                    .iter()
                    .map(|t| match t.as_str() {
                        Some(s) if s == with => Ok(true),
                        Some(s) if s == without => Ok(false),
                        _ => Err(bad(key, &format!("expected {with} or {without} entries"))),
                    })
                    .collect(),
                _ => Err(bad(
                    key,
                    &format!("expected {levels} block types (one per block_out_channels entry)"),
                )),
            }
        };
        let down_attention = types("down_block_types", "CrossAttnDownBlockMV2D", "DownBlock2D")?;
        let up_attention = types("up_block_types", "CrossAttnUpBlockMV2D", "UpBlock2D")?;
        let class_input = match str_of("class_embed_type") {
            None if v.get("class_embed_type").is_none_or(Value::is_null) => None,
            Some("projection") => Some(uint("projection_class_embeddings_input_dim", None)?),
            _ => {
                return Err(bad(
                    "class_embed_type",
                    "only projection or null is supported",
                ))
            }
        };
        let num_views = uint("num_views", Some(1))?;
        let kind = match str_of("selfattn_block") {
            Some("self_rowwise") => {
                if !flag("mvcd_attention", false)? {
                    return Err(bad(
                        "mvcd_attention",
                        "the row-wise multi-view UNet needs joint colour/normal attention (true)",
                    ));
                }
                if flag("cd_attention_mid", false)? || flag("cd_attention_last", false)? {
                    return Err(bad(
                        "cd_attention_mid",
                        "cross-domain attention in the mid/last position is not supported",
                    ));
                }
                if !flag("multiview_attention", true)? || !flag("sparse_mv_attention", true)? {
                    return Err(bad(
                        "sparse_mv_attention",
                        "the row-wise UNet needs multiview_attention and sparse_mv_attention true",
                    ));
                }
                if class_input.is_none() {
                    return Err(bad(
                        "class_embed_type",
                        "the multi-view UNet needs the projection class embedding",
                    ));
                }
                for key in ["regress_elevation", "regress_focal_length"] {
                    if !flag(key, false)? {
                        return Err(bad(key, "the multi-view UNet needs both pose regressors"));
                    }
                }
                if flag("use_dino", false)? || flag("addition_downsample", false)? {
                    return Err(bad("use_dino", "DINO features are not supported"));
                }
                UNetKind::Multiview
            }
            None if v.get("selfattn_block").is_none_or(Value::is_null) => {
                if num_views != 1 {
                    return Err(bad(
                        "num_views",
                        "a UNet without row-wise attention must have num_views 1",
                    ));
                }
                for key in [
                    "joint_attention",
                    "joint_attention_twice",
                    "cross_domain_attention",
                ] {
                    if flag(key, false)? {
                        return Err(bad(key, "only false is supported"));
                    }
                }
                UNetKind::Canonical
            }
            _ => {
                return Err(bad(
                    "selfattn_block",
                    "only self_rowwise or null is supported",
                ))
            }
        };
        let camera_input = match kind {
            UNetKind::Multiview => Some(uint("projection_camera_embeddings_input_dim", None)?),
            UNetKind::Canonical => match v.get("camera_input_dim") {
                None | Some(Value::Null) => None,
                Some(_) => Some(uint("camera_input_dim", None)?),
            },
        };
        let c = UNetConfig {
            kind,
            in_channels: uint("in_channels", Some(4))?,
            out_channels: uint("out_channels", Some(4))?,
            layers_per_block: uint("layers_per_block", Some(2))?,
            cross_attention_dim: uint("cross_attention_dim", Some(1280))?,
            norm_num_groups: uint("norm_num_groups", Some(32))?,
            norm_eps: match v.get("norm_eps") {
                None | Some(Value::Null) => 1e-5,
                Some(x) => match x.as_f64() {
                    Some(f) if f.is_finite() && f > 0.0 => f as f32,
                    _ => return Err(bad("norm_eps", "expected a positive number")),
                },
            },
            flip_sin_to_cos: flag("flip_sin_to_cos", true)?,
            freq_shift: match v.get("freq_shift") {
                None | Some(Value::Null) => 0.0,
                Some(x) => match x.as_f64() {
                    Some(f) if f.is_finite() => f as f32,
                    _ => return Err(bad("freq_shift", "expected a number")),
                },
            },
            num_regress_blocks: match kind {
                UNetKind::Multiview => uint("num_regress_blocks", Some(3))?,
                UNetKind::Canonical => 0,
            },
            block_out_channels,
            heads,
            down_attention,
            up_attention,
            class_input,
            num_views,
            camera_input,
        };
        for (i, (&ch, &h)) in c.block_out_channels.iter().zip(&c.heads).enumerate() {
            if ch % c.norm_num_groups != 0 {
                return Err(bad(
                    "norm_num_groups",
                    &format!("does not divide block_out_channels entry {ch}"),
                ));
            }
            if ch % h != 0 {
                return Err(bad(
                    "attention_head_dim",
                    &format!("{h} heads do not divide level {i}'s {ch} channels"),
                ));
            }
        }
        Ok(c)
    }

    /// Reads `<dir>/config.json`.
    pub fn from_dir(dir: &Path) -> Result<UNetConfig> {
        let path = dir.join("config.json");
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&shown, e))?;
        UNetConfig::from_json(&text, &shown)
    }

    /// Width of the time embedding (`4 * block_out_channels[0]`).
    pub fn time_dim(&self) -> usize {
        4 * self.block_out_channels[0]
    }

    /// Latent size over the deepest feature map per axis (`2^(levels - 1)`): inputs must be multiples.
    pub fn downscale(&self) -> usize {
        1 << (self.block_out_channels.len() - 1)
    }

    /// Heads of the transformers of up block `i` (the down blocks' list reversed).
    pub fn up_heads(&self, i: usize) -> usize {
        self.heads[self.heads.len() - 1 - i]
    }

    /// For up block `i`: (channels coming from below, channels out, channels of each skip it pops), as
    /// diffusers' `UNet2DConditionModel` wires them.
    pub fn up_channels(&self, i: usize) -> (usize, Vec<usize>, usize) {
        let rev: Vec<usize> = self.block_out_channels.iter().rev().copied().collect();
        let levels = rev.len();
        let out = rev[i];
        let prev = rev[i.saturating_sub(1)];
        let input = rev[(i + 1).min(levels - 1)];
        let n = self.layers_per_block + 1;
        let resnet_in = (0..n)
            .map(|j| {
                let skip = if j == n - 1 { input } else { out };
                (if j == 0 { prev } else { out }) + skip
            })
            .collect();
        (prev, resnet_in, out)
    }

    /// Every tensor the state dict of this config holds, with its shape. `regress_hidden` is the pose
    /// regressors' width (hard-coded 1280 in the original class; read from the checkpoint).
    pub fn expected_layout(&self, regress_hidden: usize) -> Vec<(String, Vec<usize>)> {
        let mut l: Vec<(String, Vec<usize>)> = Vec::new();
        let boc = &self.block_out_channels;
        let td = self.time_dim();
        let lin = |l: &mut Vec<(String, Vec<usize>)>, k: &str, o: usize, i: usize, bias: bool| {
            l.push((format!("{k}.weight"), vec![o, i]));
            if bias {
                l.push((format!("{k}.bias"), vec![o]));
            }
        };
        let conv = |l: &mut Vec<(String, Vec<usize>)>, k: &str, o: usize, i: usize, ks: usize| {
            l.push((format!("{k}.weight"), vec![o, i, ks, ks]));
            l.push((format!("{k}.bias"), vec![o]));
        };
        let norm = |l: &mut Vec<(String, Vec<usize>)>, k: &str, c: usize| {
            l.push((format!("{k}.weight"), vec![c]));
            l.push((format!("{k}.bias"), vec![c]));
        };
        let resnet = |l: &mut Vec<(String, Vec<usize>)>, k: &str, i: usize, o: usize| {
            norm(l, &format!("{k}.norm1"), i);
            conv(l, &format!("{k}.conv1"), o, i, 3);
            l.push((format!("{k}.time_emb_proj.weight"), vec![o, td]));
            l.push((format!("{k}.time_emb_proj.bias"), vec![o]));
            norm(l, &format!("{k}.norm2"), o);
            conv(l, &format!("{k}.conv2"), o, o, 3);
            if i != o {
                conv(l, &format!("{k}.conv_shortcut"), o, i, 1);
            }
        };
        let mv = self.kind == UNetKind::Multiview;
        let dc = self.cross_attention_dim;
        let transformer = |l: &mut Vec<(String, Vec<usize>)>, k: &str, c: usize| {
            norm(l, &format!("{k}.norm"), c);
            l.push((format!("{k}.proj_in.weight"), vec![c, c]));
            l.push((format!("{k}.proj_in.bias"), vec![c]));
            l.push((format!("{k}.proj_out.weight"), vec![c, c]));
            l.push((format!("{k}.proj_out.bias"), vec![c]));
            let b = format!("{k}.transformer_blocks.0");
            let attn = |l: &mut Vec<(String, Vec<usize>)>, a: &str, kv_in: usize| {
                l.push((format!("{b}.{a}.to_q.weight"), vec![c, c]));
                l.push((format!("{b}.{a}.to_k.weight"), vec![c, kv_in]));
                l.push((format!("{b}.{a}.to_v.weight"), vec![c, kv_in]));
                l.push((format!("{b}.{a}.to_out.0.weight"), vec![c, c]));
                l.push((format!("{b}.{a}.to_out.0.bias"), vec![c]));
            };
            attn(l, "attn1", c);
            attn(l, "attn2", dc);
            let mut norms = vec!["norm1", "norm2", "norm3"];
            if mv {
                attn(l, "attn_mv", c);
                norms.push("norm_mv");
            }
            for n in norms {
                norm(l, &format!("{b}.{n}"), c);
            }
            l.push((format!("{b}.ff.net.0.proj.weight"), vec![8 * c, c]));
            l.push((format!("{b}.ff.net.0.proj.bias"), vec![8 * c]));
            l.push((format!("{b}.ff.net.2.weight"), vec![c, 4 * c]));
            l.push((format!("{b}.ff.net.2.bias"), vec![c]));
        };
        conv(&mut l, "conv_in", boc[0], self.in_channels, 3);
        lin(&mut l, "time_embedding.linear_1", td, boc[0], true);
        lin(&mut l, "time_embedding.linear_2", td, td, true);
        if let Some(ci) = self.class_input {
            lin(&mut l, "class_embedding.linear_1", td, ci, true);
            lin(&mut l, "class_embedding.linear_2", td, td, true);
        }
        match (self.kind, self.camera_input) {
            (UNetKind::Multiview, Some(ci)) => {
                lin(&mut l, "camera_embedding.linear_1", td, ci, true);
                lin(&mut l, "camera_embedding.linear_2", td, td, true);
                let last = *boc.last().unwrap_or(&1);
                for r in ["elevation_regressor", "focal_regressor"] {
                    lin(
                        &mut l,
                        &format!("{r}.linear_in.0"),
                        regress_hidden,
                        2 * last,
                        true,
                    );
                    for j in 0..self.num_regress_blocks {
                        for p in ["linear1", "linear2"] {
                            lin(
                                &mut l,
                                &format!("{r}.blocks.{j}.{p}"),
                                regress_hidden,
                                regress_hidden,
                                true,
                            );
                        }
                    }
                    lin(&mut l, &format!("{r}.linear_out"), 1, regress_hidden, true);
                }
            }
            (UNetKind::Canonical, Some(ci)) => {
                lin(&mut l, "camera_embedding.0", td, ci, true);
                lin(&mut l, "camera_embedding.2", td, td, true);
            }
            _ => {}
        }
        let mut cin = boc[0];
        for (i, &c) in boc.iter().enumerate() {
            for j in 0..self.layers_per_block {
                resnet(
                    &mut l,
                    &format!("down_blocks.{i}.resnets.{j}"),
                    if j == 0 { cin } else { c },
                    c,
                );
                if self.down_attention[i] {
                    transformer(&mut l, &format!("down_blocks.{i}.attentions.{j}"), c);
                }
            }
            if i + 1 < boc.len() {
                conv(
                    &mut l,
                    &format!("down_blocks.{i}.downsamplers.0.conv"),
                    c,
                    c,
                    3,
                );
            }
            cin = c;
        }
        let last = *boc.last().unwrap_or(&1);
        resnet(&mut l, "mid_block.resnets.0", last, last);
        transformer(&mut l, "mid_block.attentions.0", last);
        resnet(&mut l, "mid_block.resnets.1", last, last);
        for i in 0..boc.len() {
            let (_, ins, out) = self.up_channels(i);
            for (j, &ci) in ins.iter().enumerate() {
                resnet(&mut l, &format!("up_blocks.{i}.resnets.{j}"), ci, out);
                if self.up_attention[i] {
                    transformer(&mut l, &format!("up_blocks.{i}.attentions.{j}"), out);
                }
            }
            if i + 1 < boc.len() {
                conv(
                    &mut l,
                    &format!("up_blocks.{i}.upsamplers.0.conv"),
                    out,
                    out,
                    3,
                );
            }
        }
        norm(&mut l, "conv_norm_out", boc[0]);
        conv(&mut l, "conv_out", self.out_channels, boc[0], 3);
        l
    }
}
