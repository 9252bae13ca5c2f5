//! The nn kernels (matmul, attention) against their CPU references over odd shapes, on the GPU with
//! validation on. Errors are ggml-style normalised squared errors `sum((gpu-cpu)^2) / sum(cpu^2)` plus a
//! max-abs bound; the CPU references accumulate in f64, so the bounds measure the kernels' f32 rounding.

mod support;

use stdgen::gpu::Tensor;
use stdgen::gpu::{Budget, Gpu};
use stdgen::kernels::attention::{broadcast_fits, record_attention_kernel, AttnOffsets};
use stdgen::kernels::cpu::attention::{attention, AttnMask, AttnShape};
use stdgen::kernels::cpu::matmul::{matmul, matmul_residual};
use stdgen::kernels::matmul::{record_matmul, record_matmul_kernel, MatmulLayout, Residual};
use stdgen::kernels::Act;
use stdgen::kernels::KernelFamily;
use support::gpu::{with_gpu, Rng};

const GUARD: f32 = -7.75e33;
const GUARDS: usize = 16;

fn rand_vec(rng: &mut Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.uniform(lo, hi)).collect()
}

/// An output tensor of `shape` whose buffer holds `GUARDS` extra floats, everything filled with `GUARD`.
fn guarded_output(
    gpu: &Gpu,
    budget: &std::sync::Arc<Budget>,
    name: &str,
    shape: &[usize],
) -> Tensor {
    let n: usize = shape.iter().product();
    let t = Tensor {
        buf: gpu
            .buffer_in(budget, name, ((n + GUARDS) * 4) as u64)
            .unwrap(),
        shape: shape.to_vec(),
    };
    t.buf.write(0, &vec![GUARD; n + GUARDS]).unwrap();
    t
}

/// Checks the guard words after `n` outputs (and returns the outputs).
fn read_guarded(t: &Tensor, what: &str) -> Vec<f32> {
    let n = t.numel();
    let all: Vec<f32> = t.buf.read(0, n + GUARDS).unwrap();
    assert!(
        all[n..].iter().all(|&g| g == GUARD),
        "{what}: wrote past its output"
    );
    all[..n].to_vec()
}

/// (normalised squared error, max abs error); panics on NaN/inf in either.
fn errors(got: &[f32], want: &[f32], what: &str) -> (f64, f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let (mut num, mut den, mut maxabs) = (0.0f64, 0.0f64, 0.0f64);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(g.is_finite(), "{what}: gpu[{i}] = {g} (cpu {w})");
        assert!(w.is_finite(), "{what}: cpu[{i}] = {w}");
        let d = g as f64 - w as f64;
        num += d * d;
        den += w as f64 * w as f64;
        maxabs = maxabs.max(d.abs());
    }
    (if den > 0.0 { num / den } else { num }, maxabs)
}

/// Matmul shapes (m, k, n): 1, primes, the tiles of every kernel +-1 (tiled 64x64; broadcast 64x256 from 192
/// columns, 64x64 below), k below, at and past the broadcast kernels' 8-step unroll, a ViT layer and a
/// large one.
const MATMUL_SHAPES: &[(usize, usize, usize)] = &[
    (1, 1, 1),
    (13, 7, 5),
    (63, 65, 64),
    (65, 129, 127),
    (33, 8, 257),
    (31, 17, 191),
    (97, 23, 255),
    (401, 48, 192),
    (600, 768, 3072),
];

/// Both matmul kernels where the device can run them (the broadcast one needs subgroups of 8 or more).
fn matmul_kernels(gpu: &Gpu) -> Vec<KernelFamily> {
    let all = [KernelFamily::Tiled, KernelFamily::Broadcast];
    let v: Vec<_> = all.into_iter().filter(|k| k.available(gpu)).collect();
    // lavapipe (the CI device) runs both; a test that silently skipped one would prove nothing there.
    if gpu.info().device_type == "cpu" {
        assert_eq!(
            v.len(),
            2,
            "the broadcast matmul kernel is unavailable on {}",
            gpu.info().name
        );
    }
    v
}

#[allow(clippy::too_many_arguments)]
fn run_matmul(
    gpu: &Gpu,
    kernel: KernelFamily,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    r: Residual,
    act: Act,
    y: &Tensor,
    (m, k, n): (usize, usize, usize),
) {
    let mut rec = gpu.record("matmul test");
    record_matmul_kernel(
        &mut rec,
        kernel,
        &x.buf,
        &w.buf,
        b.map(|b| &b.buf),
        r,
        act,
        &y.buf,
        &MatmulLayout::dense(m, k, n),
    )
    .unwrap();
    let t = rec.submit().unwrap();
    // The declared operations reach the timings, for the benchmarks' GFLOP/s.
    let flops: u64 = t.flops.iter().map(|f| f.1).sum();
    assert_eq!(flops, 2 * (m * n * k) as u64, "{kernel:?} {m}x{k}x{n}");
    // The weight's element type picks the kernel variant: matmul_f16, matmul_broadcast_f16 and
    // matmul_broadcast_narrow_f16 read f16 weights, the others f32.
    let names: Vec<&str> = t.kernels.iter().map(|k| k.0).collect();
    let f16 = w.dtype() == stdgen::gpu::DType::F16;
    assert!(
        names.len() == 1 && names[0].ends_with("_f16.main") == f16,
        "{kernel:?} {m}x{k}x{n} with {:?} weights ran {names:?}",
        w.dtype()
    );
}

/// NMSE bound for matmul: f32 sums of k terms of ~unit products have relative rounding ~sqrt(k)*6e-8,
/// so NMSE ~ k * 3.6e-15; 1e-10 leaves headroom for k = 768 and is still far below a wrong-index error.
const MATMUL_NMSE: f64 = 1e-10;

#[test]
fn matmul_matches_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(11);
        let mut worst = (0.0f64, 0.0f64);
        let kernels = matmul_kernels(gpu);
        for (si, &(m, k, n)) in MATMUL_SHAPES.iter().enumerate() {
            let x = rand_vec(&mut rng, m * k, -1.0, 1.0);
            // Weights scaled like a trained layer (1/sqrt(k)) so activations see values of order one.
            let s = 1.0 / (k as f32).sqrt();
            let w = rand_vec(&mut rng, n * k, -s, s);
            let b = rand_vec(&mut rng, n, -0.5, 0.5);
            let r = rand_vec(&mut rng, m * n, -1.0, 1.0);
            let xt = Tensor::from_slice(gpu, &budget, "x", &[m, k], &x).unwrap();
            let wt = Tensor::from_slice(gpu, &budget, "w", &[n, k], &w).unwrap();
            let bt = Tensor::from_slice(gpu, &budget, "b", &[n], &b).unwrap();
            let rt = Tensor::from_slice(gpu, &budget, "r", &[m, n], &r).unwrap();
            // The big shape runs one combination: its CPU reference alone takes seconds.
            let cases: Vec<(bool, bool, Act)> = if m * n * k > 100_000_000 {
                vec![(true, true, Act::Gelu)]
            } else {
                let mut v = Vec::new();
                for act in [Act::None, Act::Gelu, Act::Silu, Act::Relu, Act::QuickGelu] {
                    for (bias, res) in [(false, false), (true, false), (false, true), (true, true)]
                    {
                        v.push((bias, res, act));
                    }
                }
                v
            };
            for (ci, &(bias, res, act)) in cases.iter().enumerate() {
                let bref = bias.then_some(&b[..]);
                let want = if res {
                    matmul_residual(&x, &w, bref, &r, m, k, n, act)
                } else {
                    matmul(&x, &w, bref, m, k, n, act)
                };
                for &kernel in &kernels {
                    let what = format!(
                        "matmul {kernel:?} m={m} k={k} n={n} bias={bias} residual={res} act={act:?}"
                    );
                    let yt = guarded_output(gpu, &budget, "y", &[m, n]);
                    let rb = if res {
                        Residual::Buffer(&rt.buf)
                    } else {
                        Residual::None
                    };
                    run_matmul(
                        gpu,
                        kernel,
                        &xt,
                        &wt,
                        bias.then_some(&bt),
                        rb,
                        act,
                        &yt,
                        (m, k, n),
                    );
                    let got = read_guarded(&yt, &what);
                    let (nmse, maxabs) = errors(&got, &want, &what);
                    assert!(
                        nmse <= MATMUL_NMSE && maxabs <= 1e-4,
                        "{what}: nmse {nmse:e}, max abs {maxabs:e}"
                    );
                    worst = (worst.0.max(nmse), worst.1.max(maxabs));
                    // In-place residual (`y += ...`): same result as a separate residual buffer.
                    if res && si % 2 == 0 && ci % 3 == 0 {
                        let yt = guarded_output(gpu, &budget, "y in place", &[m, n]);
                        yt.buf.write(0, &r).unwrap();
                        let ip = Residual::InPlace;
                        run_matmul(
                            gpu,
                            kernel,
                            &xt,
                            &wt,
                            bias.then_some(&bt),
                            ip,
                            act,
                            &yt,
                            (m, k, n),
                        );
                        let got = read_guarded(&yt, &what);
                        let (nmse, maxabs) = errors(&got, &want, &format!("{what} in place"));
                        assert!(
                            nmse <= MATMUL_NMSE && maxabs <= 1e-4,
                            "{what} in place: nmse {nmse:e}, max {maxabs:e}"
                        );
                    }
                }
            }
        }
        eprintln!("matmul worst: nmse {:e}, max abs {:e}", worst.0, worst.1);
    });
}

#[test]
fn matmul_strided_writes_only_its_column_slice() {
    with_gpu(|gpu| {
        let mut rng = Rng(5);
        // x is columns 3..3+k of a [m, k+13] tensor; y is columns 7..7+n of a [m, n+32] tensor; r columns
        // 5..5+n of [m, n+11]. Two widths: the broadcast kernel has a narrow and a wide entry point.
        for (m, k, n) in [(67, 37, 29), (35, 21, 200)] {
            let (ldx, ldy, ldr) = (k + 13, n + 32, n + 11);
            let big_x = rand_vec(&mut rng, m * ldx, -1.0, 1.0);
            let w = rand_vec(&mut rng, n * k, -0.2, 0.2);
            let b = rand_vec(&mut rng, n, -0.5, 0.5);
            let big_r = rand_vec(&mut rng, m * ldr, -1.0, 1.0);
            let xb = gpu.buffer_from("x", &big_x).unwrap();
            let wb = gpu.buffer_from("w", &w).unwrap();
            let bb = gpu.buffer_from("b", &b).unwrap();
            let rb = gpu.buffer_from("r", &big_r).unwrap();
            let x: Vec<f32> = (0..m)
                .flat_map(|i| big_x[i * ldx + 3..i * ldx + 3 + k].to_vec())
                .collect();
            let r: Vec<f32> = (0..m)
                .flat_map(|i| big_r[i * ldr + 5..i * ldr + 5 + n].to_vec())
                .collect();
            let want = matmul_residual(&x, &w, Some(&b), &r, m, k, n, Act::Silu);
            for kernel in matmul_kernels(gpu) {
                let init = vec![GUARD; m * ldy + GUARDS];
                let yb = gpu.buffer_from("y", &init).unwrap();
                let l = MatmulLayout {
                    m,
                    k,
                    n,
                    ldx,
                    x_off: 3,
                    ldy,
                    y_off: 7,
                    ldr,
                    r_off: 5,
                };
                let mut rec = gpu.record("matmul strided test");
                record_matmul_kernel(
                    &mut rec,
                    kernel,
                    &xb,
                    &wb,
                    Some(&bb),
                    Residual::Buffer(&rb),
                    Act::Silu,
                    &yb,
                    &l,
                )
                .unwrap();
                rec.submit().unwrap();
                let got: Vec<f32> = yb.read(0, m * ldy + GUARDS).unwrap();
                let mut inside = Vec::new();
                for (idx, &g) in got.iter().enumerate() {
                    let (i, c) = (idx / ldy, idx % ldy);
                    if i < m && (7..7 + n).contains(&c) {
                        inside.push(g);
                    } else {
                        assert_eq!(
                            g, GUARD,
                            "strided matmul wrote element {idx} outside its slice"
                        );
                    }
                }
                let (nmse, maxabs) = errors(&inside, &want, "strided matmul");
                assert!(
                    nmse <= MATMUL_NMSE && maxabs <= 1e-4,
                    "strided matmul {kernel:?}: nmse {nmse:e}, max {maxabs:e}"
                );
            }
        }
    });
}

#[test]
fn matmul_rejects_mismatched_shapes() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let x = Tensor::new(gpu, &budget, "x", &[4, 8]).unwrap();
        let w = Tensor::new(gpu, &budget, "w", &[5, 9]).unwrap();
        let y = Tensor::new(gpu, &budget, "y", &[4, 5]).unwrap();
        let mut rec = gpu.record("matmul bad");
        let e = record_matmul(&mut rec, &x, &w, None, None, Act::None, &y).unwrap_err();
        // Operand shapes are the graph's to get right: a mismatch is a bug of stdgen (Internal).
        assert!(matches!(e, stdgen::Error::Internal(_)), "{e:?}");
        assert!(e.message().contains("[5, 9]"), "{}", e.message());
        assert!(rec.is_empty());
    });
}

/// (batch, heads, lq, lk, head_dim).
const ATTN_SHAPES: &[(usize, usize, usize, usize, usize)] = &[
    (6, 4, 65, 65, 12),  // tiny encoder: 6 views, 65 tokens, 48/4
    (1, 4, 48, 390, 16), // tiny cross-attention: 48 plane tokens over 6x65 condition tokens
    (1, 1, 1, 1, 1),
    (2, 3, 1, 1, 7),
    (1, 2, 127, 129, 64),
    (1, 2, 64, 33, 63),
    (2, 1, 130, 31, 5),
    (1, 3, 9, 7, 20),   // fewer keys than one step of the broadcast kernel
    (1, 2, 300, 21, 8), // past one broadcast workgroup (256 queries, 4 per thread)
];

/// The kernel families that can run `s`/`o` on this device; on lavapipe (CI) the broadcast one must be
/// among them whenever the shape allows it, so no test silently skips it.
fn attn_families(gpu: &Gpu, s: &AttnShape, o: &AttnOffsets) -> Vec<KernelFamily> {
    let mut v = vec![KernelFamily::Tiled];
    if broadcast_fits(s, o) {
        if KernelFamily::Broadcast.available(gpu) {
            v.push(KernelFamily::Broadcast);
        } else {
            assert_ne!(
                gpu.info().device_type,
                "cpu",
                "no broadcast kernel on a CPU device"
            );
        }
    }
    v
}

/// Runs one attention call into a guarded contiguous `[batch, lq, heads*head_dim]` output, checks it
/// against `want` within the attention bounds and returns (NMSE, max abs).
#[allow(clippy::too_many_arguments)]
fn check_attention(
    gpu: &Gpu,
    budget: &std::sync::Arc<Budget>,
    family: KernelFamily,
    [q, k, v]: [&Tensor; 3],
    s: &AttnShape,
    o: &AttnOffsets,
    want: &[f32],
    what: &str,
) -> (f64, f64) {
    let ot = guarded_output(gpu, budget, "out", &[s.batch, s.lq, s.heads * s.head_dim]);
    let mut rec = gpu.record("attention test");
    record_attention_kernel(&mut rec, family, &q.buf, &k.buf, &v.buf, &ot.buf, s, o).unwrap();
    rec.submit().unwrap();
    let got = read_guarded(&ot, what);
    let (nmse, maxabs) = errors(&got, want, what);
    assert!(
        nmse <= ATTN_NMSE && maxabs <= 1e-5,
        "{what}: nmse {nmse:e}, max abs {maxabs:e}"
    );
    (nmse, maxabs)
}

fn dense_offsets(k_off: usize, v_off: usize, o_stride: usize) -> AttnOffsets {
    AttnOffsets {
        q_off: 0,
        k_off,
        v_off,
        o_off: 0,
        o_stride,
    }
}

/// NMSE bound for attention: the output is a convex combination of v rows, computed in f32 with exp errors
/// of a few ulp; 1e-11 is ~100x the measured error and far below any indexing or rescaling bug.
const ATTN_NMSE: f64 = 1e-11;

#[test]
fn attention_matches_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(3);
        let mut worst = (0.0f64, 0.0f64);
        for &(batch, heads, lq, lk, dh) in ATTN_SHAPES {
            let e = heads * dh;
            // Scores up to ~|q||k| = 3*3*dh/sqrt(dh): large enough that the max subtraction matters.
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
            let what = format!("attention {s:?}");
            let qt = Tensor::from_slice(gpu, &budget, "q", &[batch, lq, e], &q).unwrap();
            let kt = Tensor::from_slice(gpu, &budget, "k", &[batch, lk, e], &k).unwrap();
            let vt = Tensor::from_slice(gpu, &budget, "v", &[batch, lk, e], &v).unwrap();
            let want = attention(&q, &k, &v, &s);
            let o = dense_offsets(0, 0, e);
            for family in attn_families(gpu, &s, &o) {
                let what = format!("{what} {family:?}");
                let (nmse, maxabs) =
                    check_attention(gpu, &budget, family, [&qt, &kt, &vt], &s, &o, &want, &what);
                worst = (worst.0.max(nmse), worst.1.max(maxabs));
            }
        }
        eprintln!("attention worst: nmse {:e}, max abs {:e}", worst.0, worst.1);
    });
}

/// Causal (CLIP text) shapes `(batch, heads, l, head_dim)`, lq = lk = l: the text encoder's 77, one token,
/// one past a tiled workgroup (65) and past two (130, where the causal key loop stops early per workgroup);
/// head_dim 24 (canon_tiny), 64 (full-size CLIP ViT-H text tower) and 80 (tiled only, two dim chunks).
const CAUSAL_SHAPES: &[(usize, usize, usize, usize)] = &[
    (2, 2, 77, 24),
    (1, 3, 1, 64),
    (1, 2, 65, 80),
    (2, 1, 130, 24),
    (1, 4, 130, 64),
    (1, 1, 77, 80),
    (3, 2, 65, 64),
    (1, 5, 1, 24),
];

#[test]
fn attention_causal_matches_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(77);
        let mut worst = (0.0f64, 0.0f64);
        for &(batch, heads, l, dh) in CAUSAL_SHAPES {
            let e = heads * dh;
            let q = rand_vec(&mut rng, batch * l * e, -3.0, 3.0);
            let k = rand_vec(&mut rng, batch * l * e, -3.0, 3.0);
            let v = rand_vec(&mut rng, batch * l * e, -1.0, 1.0);
            let s = AttnShape {
                batch,
                heads,
                lq: l,
                lk: l,
                head_dim: dh,
                q_stride: e,
                kv_stride: e,
                mask: AttnMask::Causal,
            };
            let want = attention(&q, &k, &v, &s);
            // The reference itself: query 0 sees only key 0 (its output is v row 0), the last query sees every
            // key (as without a mask), and any other row differs from the unmasked result by far more than
            // the bound below, so a kernel that ignored the flag fails.
            let full = attention(
                &q,
                &k,
                &v,
                &AttnShape {
                    mask: AttnMask::None,
                    ..s
                },
            );
            for b in 0..batch {
                let first = b * l * e;
                for c in 0..e {
                    let r = (want[first + c] - v[first + c]).abs();
                    assert!(
                        r <= 1e-6,
                        "causal reference {s:?}: row 0 col {c} off v by {r:e}"
                    );
                    let last = (b * l + l - 1) * e + c;
                    assert_eq!(want[last], full[last], "causal reference {s:?}: last row");
                }
            }
            if l > 1 {
                let (nmse, _) = errors(&full, &want, "unmasked vs causal");
                assert!(
                    nmse > 1e-4,
                    "{s:?}: the mask changes nothing (nmse {nmse:e})"
                );
            }
            let what = format!("causal attention {s:?}");
            let qt = Tensor::from_slice(gpu, &budget, "q", &[batch, l, e], &q).unwrap();
            let kt = Tensor::from_slice(gpu, &budget, "k", &[batch, l, e], &k).unwrap();
            let vt = Tensor::from_slice(gpu, &budget, "v", &[batch, l, e], &v).unwrap();
            let o = dense_offsets(0, 0, e);
            for family in attn_families(gpu, &s, &o) {
                let what = format!("{what} {family:?}");
                let (nmse, maxabs) =
                    check_attention(gpu, &budget, family, [&qt, &kt, &vt], &s, &o, &want, &what);
                worst = (worst.0.max(nmse), worst.1.max(maxabs));
            }
        }
        eprintln!(
            "causal attention worst: nmse {:e}, max abs {:e}",
            worst.0, worst.1
        );
    });
}

#[test]
fn attention_reads_packed_qkv_columns() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(9);
        // A packed [batch*L, 3E] projection output, as the transformer's self-attention produces it.
        for &(batch, heads, l, dh) in &[(6, 4, 65, 12), (1, 16, 70, 64), (2, 3, 17, 10)] {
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
            let what = format!("packed attention {s:?}");
            let t = Tensor::from_slice(gpu, &budget, "qkv", &[batch, l, 3 * e], &qkv).unwrap();
            let want = attention(&qkv, &qkv[e..], &qkv[2 * e..], &s);
            let o = dense_offsets(e, 2 * e, e);
            for family in attn_families(gpu, &s, &o) {
                let what = format!("{what} {family:?}");
                check_attention(gpu, &budget, family, [&t, &t, &t], &s, &o, &want, &what);
            }
        }
    });
}

#[test]
fn attention_strided_output_stays_in_its_columns() {
    with_gpu(|gpu| {
        let mut rng = Rng(21);
        // head_dim 8 so both kernel families run it (the broadcast one reads q, k, v as vec4; its stores are
        // per element, so an odd output offset and stride are fine).
        let (batch, heads, lq, lk, dh) = (2, 2, 9, 40, 8);
        let e = heads * dh;
        let q = rand_vec(&mut rng, batch * lq * e, -2.0, 2.0);
        let k = rand_vec(&mut rng, batch * lk * e, -2.0, 2.0);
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
        let qb = gpu.buffer_from("q", &q).unwrap();
        let kb = gpu.buffer_from("k", &k).unwrap();
        let vb = gpu.buffer_from("v", &v).unwrap();
        let ostride = e + 5;
        let o = AttnOffsets {
            q_off: 0,
            k_off: 0,
            v_off: 0,
            o_off: 3,
            o_stride: ostride,
        };
        let want = attention(&q, &k, &v, &s);
        let families = attn_families(gpu, &s, &o);
        assert!(families.len() == 2 || gpu.info().device_type != "cpu");
        for family in families {
            let ob = gpu
                .buffer_from("out", &vec![GUARD; batch * lq * ostride + GUARDS])
                .unwrap();
            let mut rec = gpu.record("attention strided test");
            record_attention_kernel(&mut rec, family, &qb, &kb, &vb, &ob, &s, &o).unwrap();
            rec.submit().unwrap();
            let got: Vec<f32> = ob.read(0, batch * lq * ostride + GUARDS).unwrap();
            let mut inside = Vec::new();
            for (idx, &g) in got.iter().enumerate() {
                if idx >= 3 && (idx - 3) / ostride < batch * lq && (idx - 3) % ostride < e {
                    inside.push(g);
                } else {
                    assert_eq!(
                        g, GUARD,
                        "strided attention wrote element {idx} outside its rows"
                    );
                }
            }
            let (nmse, maxabs) = errors(&inside, &want, "strided attention");
            assert!(
                nmse <= ATTN_NMSE && maxabs <= 1e-5,
                "strided attention {family:?}: nmse {nmse:e}, max {maxabs:e}"
            );
        }
    });
}

/// f16-weight matmul shapes (m, k, n): 1, the tile sizes +-1 and 130 in every position, odd k (so rows of W
/// start in the high half of a word), and n past 192 for the wide broadcast kernel.
const MATMUL_F16_SHAPES: &[(usize, usize, usize)] = &[
    (1, 1, 1),
    (1, 63, 65),
    (63, 65, 127),
    (65, 127, 130),
    (127, 130, 63),
    (130, 1, 1),
    (65, 127, 257),
    (33, 130, 300),
];

/// f16 weights (`Tensor::from_slice_f16`) on both kernel families: the reference is the f32 one on the
/// f16-rounded weights, within the f32 bounds (the kernels widen each weight exactly and sum in f32). The
/// unrounded reference must be measurably farther away, or the test would not notice f32 weights being read.
#[test]
fn matmul_f16_weights_match_cpu_reference_on_odd_shapes() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(17);
        let mut worst = (0.0f64, 0.0f64);
        let mut nearest_unrounded = f64::INFINITY;
        for (si, &(m, k, n)) in MATMUL_F16_SHAPES.iter().enumerate() {
            let x = rand_vec(&mut rng, m * k, -1.0, 1.0);
            let s = 1.0 / (k as f32).sqrt();
            let w = rand_vec(&mut rng, n * k, -s, s);
            let b = rand_vec(&mut rng, n, -0.5, 0.5);
            let r = rand_vec(&mut rng, m * n, -1.0, 1.0);
            let w16 = stdgen::kernels::cpu::matmul::f16_rounded(&w);
            let xt = Tensor::from_slice(gpu, &budget, "x", &[m, k], &x).unwrap();
            let wt = Tensor::from_slice_f16(gpu, &budget, "w f16", &[n, k], &w).unwrap();
            assert_eq!(wt.dtype(), stdgen::gpu::DType::F16);
            let bt = Tensor::from_slice(gpu, &budget, "b", &[n], &b).unwrap();
            let rt = Tensor::from_slice(gpu, &budget, "r", &[m, n], &r).unwrap();
            let (bias, res, act) = [
                (true, false, Act::None),
                (true, true, Act::Gelu),
                (false, true, Act::Silu),
                (false, false, Act::QuickGelu),
            ][si % 4];
            let bref = bias.then_some(&b[..]);
            let reference = |w: &[f32]| {
                if res {
                    matmul_residual(&x, w, bref, &r, m, k, n, act)
                } else {
                    matmul(&x, w, bref, m, k, n, act)
                }
            };
            let want = reference(&w16);
            let unrounded = reference(&w);
            for kernel in matmul_kernels(gpu) {
                let what = format!(
                    "matmul f16 {kernel:?} m={m} k={k} n={n} bias={bias} residual={res} act={act:?}"
                );
                let yt = guarded_output(gpu, &budget, "y", &[m, n]);
                let rb = if res {
                    Residual::Buffer(&rt.buf)
                } else {
                    Residual::None
                };
                run_matmul(
                    gpu,
                    kernel,
                    &xt,
                    &wt,
                    bias.then_some(&bt),
                    rb,
                    act,
                    &yt,
                    (m, k, n),
                );
                let got = read_guarded(&yt, &what);
                let (nmse, maxabs) = errors(&got, &want, &what);
                assert!(
                    nmse <= MATMUL_NMSE && maxabs <= 1e-4,
                    "{what}: nmse {nmse:e}, max abs {maxabs:e}"
                );
                worst = (worst.0.max(nmse), worst.1.max(maxabs));
                if k >= 63 {
                    nearest_unrounded = nearest_unrounded.min(errors(&got, &unrounded, &what).0);
                }
            }
        }
        eprintln!(
            "matmul f16 weights worst: nmse {:e}, max abs {:e}; nmse against unrounded weights at least {:e}",
            worst.0, worst.1, nearest_unrounded
        );
        // f16 rounding is up to 2^-11 relative per weight: NMSE ~1e-8 against the unrounded weights where
        // the product dominates the output (measured at least 2.9e-9 here, where bias or residual dominate).
        assert!(
            nearest_unrounded > 10.0 * MATMUL_NMSE,
            "the f16 kernels look like they read unrounded weights (nmse {nearest_unrounded:e})"
        );
    });
}

/// The strided form with an f16 weight buffer (the dtype travels with the `&Buffer`): a column slice of y.
#[test]
fn matmul_strided_reads_f16_weights_from_the_buffer() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let mut rng = Rng(19);
        for (m, k, n) in [(67, 37, 29), (35, 21, 200)] {
            let (ldx, ldy) = (k + 13, n + 32);
            let big_x = rand_vec(&mut rng, m * ldx, -1.0, 1.0);
            let w = rand_vec(&mut rng, n * k, -0.2, 0.2);
            let xb = gpu.buffer_from("x", &big_x).unwrap();
            let wt = Tensor::from_slice_f16(gpu, &budget, "w f16", &[n, k], &w).unwrap();
            let x: Vec<f32> = (0..m)
                .flat_map(|i| big_x[i * ldx + 3..i * ldx + 3 + k].to_vec())
                .collect();
            let w16 = stdgen::kernels::cpu::matmul::f16_rounded(&w);
            let want = matmul(&x, &w16, None, m, k, n, Act::Relu);
            for kernel in matmul_kernels(gpu) {
                let yb = gpu
                    .buffer_from("y", &vec![GUARD; m * ldy + GUARDS])
                    .unwrap();
                let l = MatmulLayout {
                    x_off: 3,
                    ldx,
                    y_off: 7,
                    ldy,
                    ..MatmulLayout::dense(m, k, n)
                };
                let mut rec = gpu.record("matmul strided f16 test");
                record_matmul_kernel(
                    &mut rec,
                    kernel,
                    &xb,
                    &wt.buf,
                    None,
                    Residual::None,
                    Act::Relu,
                    &yb,
                    &l,
                )
                .unwrap();
                rec.submit().unwrap();
                let got: Vec<f32> = yb.read(0, m * ldy + GUARDS).unwrap();
                let mut inside = Vec::new();
                for (idx, &g) in got.iter().enumerate() {
                    let (i, c) = (idx / ldy, idx % ldy);
                    if i < m && (7..7 + n).contains(&c) {
                        inside.push(g);
                    } else {
                        assert_eq!(g, GUARD, "wrote element {idx} outside its slice");
                    }
                }
                let (nmse, maxabs) = errors(&inside, &want, "strided f16 matmul");
                assert!(
                    nmse <= MATMUL_NMSE && maxabs <= 1e-4,
                    "strided f16 matmul {kernel:?}: nmse {nmse:e}, max {maxabs:e}"
                );
            }
        }
    });
}

/// Only the weight may be f16: an f16 x is refused with an error naming the buffer, before recording.
#[test]
fn matmul_rejects_f16_activations() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let x = Tensor::from_slice_f16(gpu, &budget, "x half", &[4, 8], &[0.5; 32]).unwrap();
        let w = Tensor::from_slice_f16(gpu, &budget, "w half", &[5, 8], &[0.5; 40]).unwrap();
        let y = Tensor::new(gpu, &budget, "y", &[4, 5]).unwrap();
        let mut rec = gpu.record("matmul f16 x");
        let e = record_matmul(&mut rec, &x, &w, None, None, Act::None, &y).unwrap_err();
        assert!(e.message().contains("'x half'"), "{}", e.message());
        assert!(rec.is_empty());
    });
}

/// An f16 weight tensor occupies half the bytes of its f32 twin in the budget (odd counts pad to a word,
/// then buffers round to 16 bytes), reads back as the f16-rounded values, and refuses values past 65504
/// with an error naming the tensor and index.
#[test]
fn f16_tensor_stores_half_the_bytes_and_round_trips() {
    with_gpu(|gpu| {
        let mut rng = Rng(23);
        for n in [4096usize, 1001, 1] {
            let v = rand_vec(&mut rng, n, -3.0, 3.0);
            let b32 = Budget::new(u64::MAX);
            let t32 = Tensor::from_slice(gpu, &b32, "w f32", &[n], &v).unwrap();
            let b16 = Budget::new(u64::MAX);
            let t16 = Tensor::from_slice_f16(gpu, &b16, "w f16", &[n], &v).unwrap();
            let words = n.div_ceil(2) as u64;
            assert_eq!(b16.used(), (words * 4).div_ceil(16) * 16, "n = {n}");
            assert_eq!(b32.used(), (n as u64 * 4).div_ceil(16) * 16, "n = {n}");
            if n % 8 == 0 {
                assert_eq!(2 * b16.used(), b32.used(), "n = {n}");
            }
            assert_eq!(t32.dtype(), stdgen::gpu::DType::F32);
            assert_eq!(
                t16.to_vec().unwrap(),
                stdgen::kernels::cpu::matmul::f16_rounded(&v),
                "n = {n}"
            );
            // Raw bits as an F16 file stores them.
            let bits: Vec<u16> = v
                .iter()
                .map(|&x| half::f16::from_f32(x).to_bits())
                .collect();
            let tb = Tensor::from_f16_bits(gpu, &b16, "w bits", &[n], &bits).unwrap();
            assert_eq!(tb.to_vec().unwrap(), t16.to_vec().unwrap(), "n = {n}");
        }
        let b = Budget::new(u64::MAX);
        // Round to nearest even: 1 + 2^-11 is halfway between 1 and 1 + 2^-10 and goes to 1.
        let t =
            Tensor::from_slice_f16(gpu, &b, "ties", &[2], &[1.0 + 1.0 / 2048.0, 65504.0]).unwrap();
        assert_eq!(t.to_vec().unwrap(), [1.0, 65504.0]);
        let e = Tensor::from_slice_f16(gpu, &b, "big", &[3], &[0.0, 1.0, -70000.0]).unwrap_err();
        assert!(matches!(e, stdgen::Error::Format(_)), "{e:?}");
        assert!(
            e.message().contains("'big'") && e.message().contains("index 2"),
            "{}",
            e.message()
        );
        let e = Tensor::from_f16_bits(gpu, &b, "short", &[3], &[0, 0]).unwrap_err();
        assert!(e.message().contains("'short'"), "{}", e.message());
    });
}
