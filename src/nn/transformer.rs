//! The triplane transformer on the GPU: 3 x L x L learned tokens, each block cross-attention to the
//! condition, self-attention and an MLP (pre-norm residuals), LoRA merged into the attention projections at
//! load time per branch; then the final LayerNorm and a 2x2 transposed convolution per plane give the
//! triplanes `[3, C, 2L, 2L]`.
//!
//! CPU reference: [`CpuModel`](crate::nn::reference::CpuModel)'s `triplanes`, op for op.

use crate::error::{Error, Result};
use crate::gpu::{Budget, Gpu, Tensor};
use crate::kernels::add::add;
use crate::kernels::attention::record_attention;
use crate::kernels::conv_transpose::conv_transpose2x2;
use crate::kernels::cpu::attention::{AttnMask, AttnShape};
use crate::kernels::Act;
use crate::nn::cameras::N_VIEWS;
use crate::nn::config::ModelConfig;
use crate::nn::device::{upload, DevLinear, DevNorm, Run};
use crate::nn::load::{adapter_merged, load_attn, load_block, load_transformer_base, Attn, Branch};
use crate::nn::weights::Weights;
use std::sync::Arc;

/// GPU time is reported under this stage name.
pub(crate) const STAGE: &str = "transformer";

/// The LoRA-affected projections of one transformer block (one copy per branch).
struct DevAttn {
    cross_q: DevLinear,
    cross_kv: DevLinear,
    cross_out: DevLinear,
    self_qkv: DevLinear,
    self_out: DevLinear,
}

impl DevAttn {
    fn upload(gpu: &Gpu, b: &Arc<Budget>, l: usize, attn: &Attn, tag: &str) -> Result<DevAttn> {
        let n = |s: &str| format!("{tag} block {l} {s}");
        Ok(DevAttn {
            cross_q: DevLinear::upload(gpu, b, &n("cross q"), &attn.cross_q)?,
            cross_kv: DevLinear::upload(gpu, b, &n("cross kv"), &attn.cross_kv)?,
            cross_out: DevLinear::upload(gpu, b, &n("cross out"), &attn.cross_out)?,
            self_qkv: DevLinear::upload(gpu, b, &n("self qkv"), &attn.self_qkv)?,
            self_out: DevLinear::upload(gpu, b, &n("self out"), &attn.self_out)?,
        })
    }
}

struct Block {
    norm1: DevNorm,
    norm2: DevNorm,
    norm3: DevNorm,
    mlp0: DevLinear,
    mlp3: DevLinear,
    attn: DevAttn,
}

/// The transformer's weights on the device, with an optional second adapter branch.
pub(crate) struct Transformer {
    pos_embed: Tensor,
    blocks: Vec<Block>,
    norm: DevNorm,
    deconv_w: Tensor,
    deconv_b: Tensor,
    /// Per block, the adapter branch's LoRA-affected projections (the rest is shared with the main branch).
    adapter: Option<Vec<DevAttn>>,
}

impl Transformer {
    /// Uploads the transformer one block at a time with the main LoRA merged, and, with `adapter` (a file
    /// of LoRA tensors only, e.g. the StdGEN++ face branch), a second copy of just the LoRA-affected
    /// projections merged from the base weights and the adapter's factors.
    pub(crate) fn load(
        gpu: &Gpu,
        b: &Arc<Budget>,
        weights: &Weights,
        adapter: Option<&Weights>,
        cfg: &ModelConfig,
    ) -> Result<Transformer> {
        let (e, lo, ch) = (cfg.transformer_dim, cfg.triplane_low_res, cfg.triplane_dim);
        let t = load_transformer_base(weights, cfg)?;
        let mut tr = Transformer {
            pos_embed: upload(gpu, b, "transformer pos", &[3 * lo * lo, e], &t.pos_embed)?,
            blocks: Vec::with_capacity(cfg.transformer_layers),
            norm: DevNorm::upload(gpu, b, "transformer norm", &t.norm)?,
            deconv_w: upload(gpu, b, "deconv w", &[e, ch, 2, 2], &t.deconv_w)?,
            deconv_b: upload(gpu, b, "deconv b", &[ch], &t.deconv_b)?,
            adapter: None,
        };
        drop(t);
        for i in 0..cfg.transformer_layers {
            let blk = load_block(weights, cfg, i, &|key| weights.merged(key))?;
            let n = |s: &str| format!("block {i} {s}");
            tr.blocks.push(Block {
                norm1: DevNorm::upload(gpu, b, &n("norm1"), &blk.norm1)?,
                norm2: DevNorm::upload(gpu, b, &n("norm2"), &blk.norm2)?,
                norm3: DevNorm::upload(gpu, b, &n("norm3"), &blk.norm3)?,
                mlp0: DevLinear::upload(gpu, b, &n("mlp0"), &blk.mlp0)?,
                mlp3: DevLinear::upload(gpu, b, &n("mlp3"), &blk.mlp3)?,
                attn: DevAttn::upload(gpu, b, i, &blk.attn, "main")?,
            });
            weights.release_pages();
        }
        if let Some(a) = adapter {
            let scale = cfg.lora_scale;
            let mut v = Vec::with_capacity(cfg.transformer_layers);
            for i in 0..cfg.transformer_layers {
                // Only the LoRA-adapted projections: the rest of the block is the main branch's.
                let attn = load_attn(cfg, i, &|key| adapter_merged(weights, a, key, scale))?;
                v.push(DevAttn::upload(gpu, b, i, &attn, "adapter")?);
                weights.release_pages();
                a.release_pages();
            }
            tr.adapter = Some(v);
        }
        Ok(tr)
    }

    /// Whether a second adapter was loaded.
    pub(crate) fn has_adapter(&self) -> bool {
        self.adapter.is_some()
    }

    /// Submissions [`Transformer::forward`] makes (one per block, the output head).
    pub(crate) fn steps(cfg: &ModelConfig) -> usize {
        cfg.transformer_layers + 1
    }

    fn attn(&self, branch: Branch, i: usize) -> Result<&DevAttn> {
        match branch {
            Branch::Main => Ok(&self.blocks[i].attn),
            Branch::Adapter => self.adapter.as_ref().map(|a| &a[i]).ok_or_else(|| {
                Error::invalid("forward: Branch::Adapter requested but no adapter was loaded")
            }),
        }
    }

    /// Fails before any work if `branch` is not loaded.
    pub(crate) fn check_branch(&self, branch: Branch) -> Result<()> {
        if self.blocks.is_empty() {
            return Ok(());
        }
        self.attn(branch, 0).map(|_| ())
    }

    /// Runs the blocks of `branch` on the condition tokens `cond` (`[6, 1 + P, D]`) and returns the
    /// triplanes `[3, C, 2L, 2L]`.
    pub(crate) fn forward(
        &self,
        gpu: &Gpu,
        c: &ModelConfig,
        cond: Tensor,
        branch: Branch,
        run: &mut Run<'_>,
    ) -> Result<Tensor> {
        self.check_branch(branch)?;
        let (e, lo) = (c.transformer_dim, c.triplane_low_res);
        let n_tok = 3 * lo * lo;
        let n_cond = N_VIEWS * cond.shape.get(1).copied().unwrap_or(0);
        let th = c.transformer_heads;
        let hd = e / th;
        let b = Budget::new(u64::MAX);
        let ten = |name: &str, shape: &[usize]| Tensor::new(gpu, &b, name, shape);
        let tx = ten("tokens", &[n_tok, e])?;
        let n1 = ten("norm1", &[n_tok, e])?;
        let q = ten("cross q", &[n_tok, e])?;
        let kv = ten("cross kv", &[n_cond, 2 * e])?;
        let a = ten("transformer attention", &[n_tok, e])?;
        let ca = ten("cross attn", &[n_tok, e])?;
        let n2 = ten("norm2", &[n_tok, e])?;
        let sqkv = ten("self qkv", &[n_tok, 3 * e])?;
        let sa = ten("self attn", &[n_tok, e])?;
        let n3 = ten("norm3", &[n_tok, e])?;
        let mh = ten("transformer mlp hidden", &[n_tok, c.transformer_mlp_dim])?;
        let mo = ten("transformer mlp", &[n_tok, e])?;
        for (i, blk) in self.blocks.iter().enumerate() {
            let at = self.attn(branch, i)?;
            let mut rec = gpu.record("transformer block");
            if i == 0 {
                rec.copy(&self.pos_embed.buf, 0, &tx.buf, 0, (n_tok * e * 4) as u64)?;
            }
            blk.norm1.record(&mut rec, &tx, None, &n1)?;
            at.cross_q.record(&mut rec, &n1, Act::None, &q)?;
            at.cross_kv.record(&mut rec, &cond, Act::None, &kv)?;
            let shape = AttnShape {
                batch: 1,
                heads: th,
                lq: n_tok,
                lk: n_cond,
                head_dim: hd,
                q_stride: e,
                kv_stride: 2 * e,
                mask: AttnMask::None,
            };
            record_attention(&mut rec, &q, &kv, &kv, &shape, 0, 0, e, &a)?;
            at.cross_out.record(&mut rec, &a, Act::None, &ca)?;
            add(&mut rec, &tx, &ca, &tx)?;
            blk.norm2.record(&mut rec, &tx, None, &n2)?;
            at.self_qkv.record(&mut rec, &n2, Act::None, &sqkv)?;
            let shape = AttnShape {
                batch: 1,
                heads: th,
                lq: n_tok,
                lk: n_tok,
                head_dim: hd,
                q_stride: 3 * e,
                kv_stride: 3 * e,
                mask: AttnMask::None,
            };
            record_attention(&mut rec, &sqkv, &sqkv, &sqkv, &shape, 0, e, 2 * e, &a)?;
            at.self_out.record(&mut rec, &a, Act::None, &sa)?;
            add(&mut rec, &tx, &sa, &tx)?;
            blk.norm3.record(&mut rec, &tx, None, &n3)?;
            blk.mlp0.record(&mut rec, &n3, Act::Gelu, &mh)?;
            blk.mlp3.record(&mut rec, &mh, Act::None, &mo)?;
            add(&mut rec, &tx, &mo, &tx)?;
            run.submit(STAGE, rec)?;
            if i == 0 {
                for (name, x) in [
                    ("norm1", &n1),
                    ("cross_attn", &ca),
                    ("norm2", &n2),
                    ("self_attn", &sa),
                    ("norm3", &n3),
                    ("mlp", &mo),
                ] {
                    run.trace(&format!("tr_layer0_{name}"), &[1, n_tok, e], x)?;
                }
            }
            run.trace(&format!("tr_layer{i}_out"), &[1, n_tok, e], &tx)?;
            run.step()?;
        }
        drop((n1, q, kv, a, ca, n2, sqkv, sa, n3, mh, mo, cond));
        let ch = c.triplane_dim;
        let hi = 2 * lo;
        let xn = ten("transformer norm", &[3, lo * lo, e])?;
        // The planes outlive this call, so they are not counted in the forward pass's scratch budget.
        let planes = Tensor::new(gpu, &Budget::new(u64::MAX), "triplanes", &[3, ch, hi, hi])?;
        {
            let mut rec = gpu.record("triplane head");
            self.norm.record(&mut rec, &tx, None, &xn)?;
            conv_transpose2x2(&mut rec, &xn, &self.deconv_w, &self.deconv_b, &planes)?;
            run.submit(STAGE, rec)?;
        }
        run.trace("tr_norm_out", &[1, n_tok, e], &xn)?;
        run.trace("tr_deconv_out", &[3, ch, hi, hi], &planes)?;
        run.trace("planes", &[1, 3, ch, hi, hi], &planes)?;
        run.step()?;
        Ok(planes)
    }
}
