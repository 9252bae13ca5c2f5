//! The attention kernel past one 64-column head-dim chunk (the tiled kernel cuts wider heads into chunks,
//! one workgroup per chunk of output columns, scores summed over every chunk) against the CPU reference
//! over odd shapes, on the GPU with validation on: head dims 65, 127, 160 and 512 (the full-size VAE's single
//! head), token counts like 37, packed q|k|v columns, and the refusal past `MAX_HEAD_DIM`. Errors are
//! normalised squared errors `sum((gpu-cpu)^2) / sum(cpu^2)` plus max abs; the reference is f64.

mod support;

use stdgen::gpu::{Budget, Gpu, Tensor};
use stdgen::kernels::attention::{
    broadcast_fits, record_attention_kernel, record_attention_strided, AttnOffsets, MAX_HEAD_DIM,
};
use stdgen::kernels::cpu::attention::{attention, AttnMask, AttnShape};
use stdgen::kernels::KernelFamily;
use support::gpu::{with_gpu, Rng};

const GUARD: f32 = -7.75e33;
const GUARDS: usize = 16;

/// NMSE bound, the same as the narrow-head tests' (tests/nn_kernels_gpu.rs): f32 scores summed over up to
/// 8 chunks and the online softmax; measured worst 1.1e-13 (max abs 7.2e-7) on lavapipe, so 1e-11 is ~100x
/// that and far below a chunk or column mix-up (NMSE ~1).
const NMSE: f64 = 1e-11;
/// Max abs bound on outputs in [-1, 1].
const MAX_ABS: f64 = 1e-5;

fn rand_vec(rng: &mut Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.uniform(lo, hi)).collect()
}

/// Runs one call into a guarded contiguous output and returns (NMSE, max abs) against `want`, after
/// checking guards and NaN/inf.
#[allow(clippy::too_many_arguments)]
fn run(
    gpu: &Gpu,
    family: Option<KernelFamily>,
    [q, k, v]: [&Tensor; 3],
    s: &AttnShape,
    o: &AttnOffsets,
    want: &[f32],
    what: &str,
) -> (f64, f64) {
    let budget = Budget::new(u64::MAX);
    let n = s.batch * s.lq * s.heads * s.head_dim;
    let out = gpu
        .buffer_in(&budget, "out", ((n + GUARDS) * 4) as u64)
        .unwrap();
    out.write(0, &vec![GUARD; n + GUARDS]).unwrap();
    let mut rec = gpu.record("attention head dim test");
    match family {
        Some(f) => record_attention_kernel(&mut rec, f, &q.buf, &k.buf, &v.buf, &out, s, o),
        None => record_attention_strided(&mut rec, &q.buf, &k.buf, &v.buf, &out, s, o),
    }
    .unwrap_or_else(|e| panic!("{what}: {e}"));
    rec.submit().unwrap();
    let all: Vec<f32> = out.read(0, n + GUARDS).unwrap();
    assert!(
        all[n..].iter().all(|&g| g == GUARD),
        "{what}: wrote past its output"
    );
    let (mut num, mut den, mut maxabs) = (0.0f64, 0.0f64, 0.0f64);
    for (i, (&g, &w)) in all[..n].iter().zip(want).enumerate() {
        assert!(g.is_finite(), "{what}: gpu[{i}] = {g} (cpu {w})");
        let d = g as f64 - w as f64;
        num += d * d;
        den += w as f64 * w as f64;
        maxabs = maxabs.max(d.abs());
    }
    let nmse = num / den;
    assert!(
        nmse <= NMSE && maxabs <= MAX_ABS,
        "{what}: nmse {nmse:e} (bound {NMSE:e}), max abs {maxabs:e} (bound {MAX_ABS:e})"
    );
    (nmse, maxabs)
}

#[test]
fn attention_wide_heads_match_cpu_reference() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(65);
        let mut worst = (0.0f64, 0.0f64);
        // (batch, heads, lq, lk, head_dim): one column past a chunk, an odd width, the UNets' widest head,
        // the VAE's single 512 head (64 tokens = an 8x8 latent), and a dim that ends mid-vec4.
        for &(batch, heads, lq, lk, dh) in &[
            (1, 1, 37, 37, 65),
            (2, 3, 37, 41, 127),
            (1, 2, 70, 37, 160),
            (1, 1, 64, 64, 512),
            (1, 1, 37, 5, 510),
        ] {
            let e = heads * dh;
            let q = rand_vec(&mut rng, batch * lq * e, -3.0, 3.0);
            let k = rand_vec(&mut rng, batch * lk * e, -3.0, 3.0);
            let v = rand_vec(&mut rng, batch * lk * e, -1.0, 1.0);
            let s = AttnShape {
                batch,
                heads,
                lq,
                lk,
                head_dim: dh,
                q_stride: e,
                kv_stride: e,
                mask: AttnMask::None,
            };
            let o = AttnOffsets {
                q_off: 0,
                k_off: 0,
                v_off: 0,
                o_off: 0,
                o_stride: e,
            };
            assert!(
                !broadcast_fits(&s, &o),
                "{s:?} must run on the tiled kernel"
            );
            let qt = Tensor::from_slice(gpu, &budget, "q", &[batch, lq, e], &q).unwrap();
            let kt = Tensor::from_slice(gpu, &budget, "k", &[batch, lk, e], &k).unwrap();
            let vt = Tensor::from_slice(gpu, &budget, "v", &[batch, lk, e], &v).unwrap();
            let want = attention(&q, &k, &v, &s);
            // The default route (broadcast on lavapipe for narrow heads) must pick the tiled kernel here.
            let r = run(gpu, None, [&qt, &kt, &vt], &s, &o, &want, &format!("{s:?}"));
            worst = (worst.0.max(r.0), worst.1.max(r.1));
        }
        eprintln!(
            "wide-head attention worst: nmse {:e}, max abs {:e}",
            worst.0, worst.1
        );
    });
}

#[test]
fn attention_wide_heads_read_packed_qkv_columns() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(160);
        // A packed [L, 3E] projection with two 160-wide heads: chunk offsets must stay inside each head.
        let (batch, heads, l, dh) = (1, 2, 37, 160);
        let e = heads * dh;
        let qkv = rand_vec(&mut rng, batch * l * 3 * e, -2.0, 2.0);
        let s = AttnShape {
            batch,
            heads,
            lq: l,
            lk: l,
            head_dim: dh,
            q_stride: 3 * e,
            kv_stride: 3 * e,
            mask: AttnMask::None,
        };
        let t = Tensor::from_slice(gpu, &budget, "qkv", &[batch, l, 3 * e], &qkv).unwrap();
        let want = attention(&qkv, &qkv[e..], &qkv[2 * e..], &s);
        let o = AttnOffsets {
            q_off: 0,
            k_off: e,
            v_off: 2 * e,
            o_off: 0,
            o_stride: e,
        };
        let r = run(
            gpu,
            Some(KernelFamily::Tiled),
            [&t, &t, &t],
            &s,
            &o,
            &want,
            "packed 2x160",
        );
        eprintln!("packed 2x160: nmse {:e}, max abs {:e}", r.0, r.1);
    });
}

#[test]
fn attention_refuses_head_dim_past_the_limit() {
    with_gpu(|gpu| {
        let dh = MAX_HEAD_DIM + 1;
        let buf = gpu.buffer_from("x", &vec![0.0f32; 2 * dh]).unwrap();
        let s = AttnShape {
            batch: 1,
            heads: 1,
            lq: 2,
            lk: 2,
            head_dim: dh,
            q_stride: dh,
            kv_stride: dh,
            mask: AttnMask::None,
        };
        let o = AttnOffsets {
            q_off: 0,
            k_off: 0,
            v_off: 0,
            o_off: 0,
            o_stride: dh,
        };
        let mut rec = gpu.record("attention refusal");
        let e = record_attention_strided(&mut rec, &buf, &buf, &buf, &buf, &s, &o).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("head_dim") && m.contains("513") && m.contains("512"),
            "{m}"
        );
    });
}

/// The full-size VAE (`stdgen_diffusion_full/layout.json`, multiview_vae): its mid block is one head of 512
/// channels. Loading a folder with that config and no weights must get past the head-size check to the
/// weights file (the check refused it by name while the kernel stopped at 64).
#[test]
fn vae_full_size_config_gets_past_the_attention_head_dim_check() {
    const FULL: &str = r#"{"_class_name": "AutoencoderKL", "in_channels": 3, "out_channels": 3,
        "down_block_types": ["DownEncoderBlock2D", "DownEncoderBlock2D", "DownEncoderBlock2D", "DownEncoderBlock2D"],
        "up_block_types": ["UpDecoderBlock2D", "UpDecoderBlock2D", "UpDecoderBlock2D", "UpDecoderBlock2D"],
        "block_out_channels": [128, 256, 512, 512], "layers_per_block": 2, "act_fn": "silu",
        "latent_channels": 4, "norm_num_groups": 32, "sample_size": 768, "scaling_factor": 0.18215,
        "force_upcast": true}"#;
    let cfg = stdgen::nn::diffusion::VaeConfig::from_json(FULL, "full").unwrap();
    assert_eq!(cfg.block_out_channels.last(), Some(&512));
    assert!(cfg.mid_attention);
    with_gpu(|gpu| {
        let dir = std::env::temp_dir().join(format!("stdgen-vae-full-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("config.json"), FULL).unwrap();
        let m = match stdgen::nn::diffusion::Vae::load(gpu, &dir) {
            Ok(_) => panic!("loaded a VAE without weights"),
            Err(e) => e.to_string(),
        };
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            m.contains("diffusion_pytorch_model.safetensors") && !m.contains("head_dim"),
            "{m}"
        );
    });
}
