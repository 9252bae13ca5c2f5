//! The DDIM sampler against the reference runs of diffusers 0.27.2 (`mv_tiny`: leading spacing, eta 1 with
//! the run's own variance noise; `canon_tiny`: zero-terminal-SNR, trailing spacing, eta 0): the schedule, the
//! timesteps, every recorded step on the CPU and on the `ddim_step` kernel; the kernel against its CPU
//! reference over odd sizes with guard words; config errors; each beta schedule and spacing against closed
//! forms derived here; the seeded noise source.
//!
//! Bounds were set a small factor above the measured errors (printed with `--nocapture`).

mod support;

use serde_json::Value;
use std::path::Path;
use std::sync::Arc;
use stdgen::gpu::{Budget, Gpu, Tensor};
use stdgen::kernels::cpu;
use stdgen::kernels::ddim_step::{record_ddim_step, Prediction, StepCoefficients};
use stdgen::nn::diffusion::ddim::VarianceNoise;
use stdgen::nn::diffusion::{Ddim, DdimConfig, GaussianNoise, TimestepSpacing};
use stdgen::Error;
use support::gpu::{with_gpu, Rng};
use support::{golden_path, Golden};

const MV_CONFIG: &str = "mv_tiny/scheduler/scheduler_config.json";
const CANON_CONFIG: &str = "canon_tiny/scheduler-zerosnr/scheduler_config.json";

fn scheduler(rel: &str) -> Ddim {
    Ddim::from_file(Path::new(&golden_path(rel))).unwrap()
}

fn case_config(case: &str) -> Value {
    let text = std::fs::read_to_string(golden_path(&format!("{case}/config.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// (relative L2 error, max abs error), after checking that `got` is finite.
fn errors(what: &str, got: &[f32], want: &[f32]) -> (f64, f32) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    if let Some(i) = got.iter().position(|v| !v.is_finite()) {
        panic!("{what}: value {i} is {}", got[i]);
    }
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (&g, &w) in got.iter().zip(want) {
        num += ((g - w) as f64).powi(2);
        den += (w as f64).powi(2);
    }
    ((num / den.max(1e-300)).sqrt(), max_abs(got, want))
}

// alphas_cumprod, f32 as torch computes it. mv_tiny (scaled_linear): bitwise equal (0 of 1000 differ).
// canon_tiny (scaled_linear + zero-SNR rescale, followed op for op): measured max abs 3.58e-7, max relative
// 3.8e-6 (709 of 1000 differ by a few ulps). The reference's f32 sqrt is not always correctly rounded: one-ulp
// changes to 162 of the 1000 square roots reproduce 993 of its values (see src/nn/diffusion/ddim.rs).
const MV_ALPHAS_MAX_ABS: f32 = 0.0;
const CANON_ALPHAS_MAX_ABS: f32 = 1e-6;
const CANON_ALPHAS_MAX_REL: f32 = 1e-5;

#[test]
fn ddim_alphas_cumprod_match_diffusers_for_both_configs() {
    for (case, rel, bound_abs, bound_rel) in [
        ("mv_tiny", MV_CONFIG, MV_ALPHAS_MAX_ABS, 0.0),
        (
            "canon_tiny",
            CANON_CONFIG,
            CANON_ALPHAS_MAX_ABS,
            CANON_ALPHAS_MAX_REL,
        ),
    ] {
        let s = scheduler(rel);
        let want = Golden::open(&format!("{case}/case.safetensors")).f32("ddim_alphas_cumprod");
        let got = s.alphas_cumprod();
        let e = max_abs(got, &want);
        let r = got
            .iter()
            .zip(&want)
            .filter(|(_, w)| **w > 0.0)
            .map(|(g, w)| (g - w).abs() / w)
            .fold(0.0f32, f32::max);
        let n_diff = got
            .iter()
            .zip(&want)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        println!(
            "{case}: alphas_cumprod max abs error {e:.3e} (bound {bound_abs:.0e}), max relative {r:.3e} (bound {bound_rel:.0e}), {n_diff} of {} differ",
            want.len()
        );
        assert!(
            e <= bound_abs && r <= bound_rel,
            "{case}: alphas_cumprod max abs {e:e}, relative {r:e}"
        );
        assert_eq!(
            got[got.len() - 1] == 0.0,
            case == "canon_tiny",
            "{case}: terminal alpha product"
        );
    }
}

#[test]
fn ddim_timesteps_and_step_numbers_match_the_reference_runs() {
    for (case, rel, ts_name, eta) in [
        ("mv_tiny", MV_CONFIG, "pipe_timesteps", 1.0f32),
        ("canon_tiny", CANON_CONFIG, "timesteps", 0.0),
    ] {
        let mut s = scheduler(rel);
        let ts = s.set_timesteps(3).unwrap().to_vec();
        let golden = Golden::open(&format!("{case}/case.safetensors"));
        assert_eq!(ts, golden.i64(ts_name), "{case}: timesteps");
        let cfg = case_config(case);
        let per_step = cfg["schedule_per_step"].as_array().unwrap();
        assert!(!per_step.is_empty());
        for row in per_step {
            let step = row["step"].as_u64().unwrap() as usize;
            let t = row["t"].as_i64().unwrap();
            assert_eq!(ts[step], t, "{case} step {step}: t");
            let n = s.step_numbers(t, eta).unwrap();
            assert_eq!(
                n.prev_t,
                row["prev_t"].as_i64().unwrap(),
                "{case} step {step}: prev_t"
            );
            let (a, ap) = (
                row["alpha_prod_t"].as_f64().unwrap(),
                row["alpha_prod_t_prev"].as_f64().unwrap(),
            );
            // The file holds the f32 values widened to f64; canon's t = 666 is one ulp off (see above).
            let ea = (n.alpha_prod_t as f64 - a).abs();
            let eap = (n.alpha_prod_t_prev as f64 - ap).abs();
            println!("{case} step {step}: t {t} prev_t {} alpha_prod_t err {ea:.2e}, alpha_prod_t_prev err {eap:.2e}", n.prev_t);
            let bound = if case == "mv_tiny" { 1e-9 } else { 1e-7 };
            assert!(
                ea <= bound && eap <= bound,
                "{case} step {step}: alpha products {n:?} vs {a} {ap}"
            );
            if let Some(v) = row.get("variance").and_then(Value::as_f64) {
                let ev = (n.variance as f64 - v).abs() / v;
                let es = (n.std_dev_t as f64 - row["std_dev_t"].as_f64().unwrap()).abs()
                    / n.std_dev_t as f64;
                // config.json's variance is the generator's f64 evaluation from the f32 alpha products; the
                // scheduler's is f32 as in diffusers (1 - a/a_prev cancels at t = 1: measured 1.3e-5).
                println!(
                    "{case} step {step}: variance rel err vs f64 {ev:.2e}, std_dev_t {es:.2e}"
                );
                assert!(
                    ev <= 3e-5 && es <= 2e-5,
                    "{case} step {step}: variance {n:?} vs {v}"
                );
            }
        }
    }
}

/// One recorded step of a reference run.
struct GoldenStep {
    what: String,
    t: i64,
    eta: f32,
    latents_in: Vec<f32>,
    model_output: Vec<f32>,
    noise: Option<Vec<f32>>,
    latents_out: Vec<f32>,
}

fn golden_steps() -> Vec<(Ddim, Vec<GoldenStep>)> {
    let mut out = Vec::new();
    let mut mv = scheduler(MV_CONFIG);
    let ts = mv.set_timesteps(3).unwrap().to_vec();
    let g = Golden::open("mv_tiny/case.safetensors");
    let mut steps = Vec::new();
    for level in 0..3 {
        for (step, &t) in ts.iter().enumerate() {
            let p = format!("pipe_level{level}_step{step}");
            steps.push(GoldenStep {
                what: format!("mv_tiny level {level} step {step} (t {t}, eta 1)"),
                t,
                eta: 1.0,
                latents_in: g.f32(&format!("{p}_latents_in")),
                model_output: g.f32(&format!("{p}_noise_pred_cfg")),
                noise: Some(g.f32(&format!("{p}_variance_noise"))),
                latents_out: g.f32(&format!("{p}_latents_out")),
            });
        }
    }
    out.push((mv, steps));
    let mut canon = scheduler(CANON_CONFIG);
    let ts = canon.set_timesteps(3).unwrap().to_vec();
    let g = Golden::open("canon_tiny/case.safetensors");
    let steps = ts
        .iter()
        .enumerate()
        .map(|(step, &t)| GoldenStep {
            what: format!("canon_tiny step {step} (t {t}, eta 0)"),
            t,
            eta: 0.0,
            latents_in: g.f32(&format!("step{step}_latents_in")),
            model_output: g.f32(&format!("step{step}_noise_pred_cfg")),
            noise: None,
            latents_out: g.f32(&format!("step{step}_latents_out")),
        })
        .collect();
    out.push((canon, steps));
    out
}

// Every golden step, relative L2 and max abs against diffusers' prev_sample. Measured (CPU reference and
// lavapipe alike, the kernel equals its CPU reference bitwise): mv_tiny steps 1 and 2 of every level bitwise
// equal; mv_tiny step 0 (t 667) rel L2 7.6e-8, max abs 4.8e-7 (about half the values one ulp off: the
// reference's sqrt(1 - a) and direction factor are one ulp above the f32 evaluation there); canon_tiny steps 0
// and 1 rel L2 1.0e-7, max abs 9.5e-7 (a_prev at t 666 is the one-ulp-off rescaled alpha product), step 2
// bitwise.
const STEP_REL_L2: f64 = 1e-6;
const STEP_MAX_ABS: f32 = 2e-6;

fn check_step(what: &str, got: &[f32], want: &[f32]) -> (f64, f32) {
    let (rel, abs) = errors(what, got, want);
    assert!(
        rel <= STEP_REL_L2 && abs <= STEP_MAX_ABS,
        "{what}: rel L2 {rel:.3e} (bound {STEP_REL_L2:.0e}), max abs {abs:.3e} (bound {STEP_MAX_ABS:.0e})"
    );
    (rel, abs)
}

#[test]
fn ddim_step_cpu_matches_every_golden_step() {
    for (s, steps) in golden_steps() {
        for g in &steps {
            let noise = match &g.noise {
                Some(z) => VarianceNoise::Given(z),
                None => VarianceNoise::None,
            };
            let got = s
                .step_cpu(g.t, g.eta, &g.model_output, &g.latents_in, noise)
                .unwrap();
            let (rel, abs) = check_step(&g.what, &got, &g.latents_out);
            let exact = got
                .iter()
                .zip(&g.latents_out)
                .filter(|(a, b)| a.to_bits() == b.to_bits())
                .count();
            println!(
                "cpu {}: rel L2 {rel:.3e}, max abs {abs:.3e}, {exact} of {} bitwise equal",
                g.what,
                got.len()
            );
        }
    }
}

fn upload(gpu: &Gpu, b: &Arc<Budget>, name: &str, data: &[f32]) -> Tensor {
    Tensor::from_slice(gpu, b, name, &[data.len()], data).unwrap()
}

/// Guard words after every output buffer.
const GUARD: usize = 16;
const GUARD_WORD: u32 = 0xDEAD_BEEF;

fn guarded_output(gpu: &Gpu, b: &Arc<Budget>, n: usize) -> Tensor {
    let buf = gpu
        .buffer_in(b, "ddim_step out", ((n + GUARD) * 4) as u64)
        .unwrap();
    buf.write(0, &vec![GUARD_WORD; n + GUARD]).unwrap();
    Tensor {
        buf,
        shape: vec![n],
    }
}

fn read_guarded(t: &Tensor, what: &str) -> Vec<f32> {
    let n = t.numel();
    let words: Vec<u32> = t.buf.read(0, n + GUARD).unwrap();
    assert!(
        words[n..].iter().all(|&w| w == GUARD_WORD),
        "{what}: wrote past its output"
    );
    words[..n].iter().map(|&w| f32::from_bits(w)).collect()
}

#[test]
fn ddim_step_gpu_matches_every_golden_step() {
    with_gpu(|gpu| {
        let b = Budget::new(u64::MAX);
        for (s, steps) in golden_steps() {
            for g in &steps {
                let x = upload(gpu, &b, "latents", &g.latents_in);
                let m = upload(gpu, &b, "model output", &g.model_output);
                let z = g
                    .noise
                    .as_ref()
                    .map(|z| upload(gpu, &b, "variance noise", z));
                let out = guarded_output(gpu, &b, g.latents_in.len());
                let mut rec = gpu.record("ddim_step golden");
                s.record_step(&mut rec, g.t, g.eta, &m, &x, z.as_ref(), &out)
                    .unwrap();
                // In place, as the sampling loop updates its latents.
                s.record_step(&mut rec, g.t, g.eta, &m, &x, z.as_ref(), &x)
                    .unwrap();
                rec.submit().unwrap();
                let got = read_guarded(&out, &g.what);
                let (rel, abs) = check_step(&g.what, &got, &g.latents_out);
                let cpu = s
                    .step_cpu(
                        g.t,
                        g.eta,
                        &g.model_output,
                        &g.latents_in,
                        match &g.noise {
                            Some(z) => VarianceNoise::Given(z),
                            None => VarianceNoise::None,
                        },
                    )
                    .unwrap();
                let vs_cpu = max_abs(&got, &cpu);
                println!("gpu {}: rel L2 {rel:.3e}, max abs {abs:.3e}; vs CPU reference max abs {vs_cpu:.3e}", g.what);
                assert_eq!(x.to_vec().unwrap(), got, "{}: in place", g.what);
            }
        }
    });
}

/// Inputs for the kernel table: latents and model outputs O(1), noise N(0,1).
fn random_inputs(rng: &mut Rng, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let x = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
    let m = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
    let mut g = GaussianNoise::new(n as u64);
    (x, m, g.draw(n))
}

const KERNEL_VS_CPU_MAX_ABS: f32 = 4e-6;

#[test]
fn ddim_step_kernel_matches_cpu_reference_on_odd_sizes() {
    with_gpu(|gpu| {
        let b = Budget::new(u64::MAX);
        let mut rng = Rng(77);
        let (mut cases, mut worst) = (0, 0.0f32);
        for &n in &[1usize, 13, 255, 257, 100_003] {
            let (x, m, z) = random_inputs(&mut rng, n);
            let (xt, mt, zt) = (
                upload(gpu, &b, "x", &x),
                upload(gpu, &b, "m", &m),
                upload(gpu, &b, "z", &z),
            );
            for prediction in [Prediction::Epsilon, Prediction::Sample, Prediction::V] {
                for (add_noise, clip_range) in [(false, None), (true, None), (true, Some(1.0f32))] {
                    let c = StepCoefficients {
                        prediction,
                        sqrt_alpha_prod_t: 0.7f32.sqrt(),
                        sqrt_beta_prod_t: 0.3f32.sqrt(),
                        sqrt_alpha_prod_t_prev: 0.9f32.sqrt(),
                        direction: 0.05f32.sqrt(),
                        std_dev_t: 0.05f32.sqrt() * add_noise as u32 as f32,
                        add_noise,
                        clip_range,
                    };
                    let what = format!(
                        "ddim_step n {n} {prediction:?} noise {add_noise} clip {clip_range:?}"
                    );
                    let out = guarded_output(gpu, &b, n);
                    let mut rec = gpu.record("ddim_step table");
                    record_ddim_step(&mut rec, &c, &xt, &mt, add_noise.then_some(&zt), &out)
                        .unwrap();
                    rec.submit().unwrap();
                    let got = read_guarded(&out, &what);
                    let want = cpu::ddim_step::ddim_step(&c.params(n as u32), &x, &m, &z);
                    assert!(
                        want.iter().all(|v| v.is_finite()),
                        "{what}: reference not finite"
                    );
                    if let Some(i) = got.iter().position(|v| !v.is_finite()) {
                        panic!("{what}: value {i} is {}", got[i]);
                    }
                    // Measured on lavapipe: bitwise equal (the same f32 operations, none contracted). SPIR-V
                    // lets a driver fuse a multiply and an add, which moves a value by about an ulp of the
                    // largest term (|terms| < 12 here): the bound allows that, not more.
                    let e = max_abs(&got, &want);
                    worst = worst.max(e);
                    assert!(
                        e <= KERNEL_VS_CPU_MAX_ABS,
                        "{what}: max abs {e:e} vs the CPU reference (bound {KERNEL_VS_CPU_MAX_ABS:e})"
                    );
                    if clip_range.is_some() && n >= 13 {
                        // x0 reaches |x0| > 1 for these inputs, so clipping must change the result.
                        let unclipped = StepCoefficients {
                            clip_range: None,
                            ..c
                        };
                        let u = cpu::ddim_step::ddim_step(&unclipped.params(n as u32), &x, &m, &z);
                        assert!(u != want, "{what}: clipping changed nothing");
                    }
                    cases += 1;
                }
            }
        }
        println!("ddim_step: {cases} cases, worst max abs vs the CPU reference {worst:.3e} (bound {KERNEL_VS_CPU_MAX_ABS:.0e})");
    });
}

#[test]
fn ddim_step_kernel_refuses_mismatched_inputs() {
    with_gpu(|gpu| {
        let b = Budget::new(u64::MAX);
        let x = upload(gpu, &b, "x", &[0.0; 8]);
        let m = upload(gpu, &b, "m", &[0.0; 7]);
        let s = {
            let mut s = scheduler(MV_CONFIG);
            s.set_timesteps(3).unwrap();
            s
        };
        let mut rec = gpu.record("ddim_step refusals");
        let e = s
            .record_step(&mut rec, 667, 0.0, &m, &x, None, &x)
            .unwrap_err();
        assert!(matches!(e, Error::InvalidArgument(_)), "{e}");
        let e = s
            .record_step(&mut rec, 667, 1.0, &x, &x, None, &x)
            .unwrap_err();
        assert!(e.to_string().contains("variance noise"), "{e}");
        let e = s
            .record_step(&mut rec, 1000, 0.0, &x, &x, None, &x)
            .unwrap_err();
        assert!(e.to_string().contains("timestep 1000"), "{e}");
    });
}

fn mv_json() -> Value {
    serde_json::from_str(&std::fs::read_to_string(golden_path(MV_CONFIG)).unwrap()).unwrap()
}

fn config_with(key: &str, v: Value) -> stdgen::Result<DdimConfig> {
    let mut j = mv_json();
    j[key] = v;
    DdimConfig::from_json(&j.to_string())
}

#[test]
fn ddim_config_errors_name_the_field_and_value() {
    let cases: Vec<(&str, Value, &str)> = vec![
        ("_class_name", Value::from("DDPMScheduler"), "DDPMScheduler"),
        ("thresholding", Value::from(true), "thresholding"),
        ("beta_schedule", Value::from("sigmoid"), "sigmoid"),
        ("prediction_type", Value::from("flow"), "flow"),
        ("timestep_spacing", Value::from("karras"), "karras"),
        ("steps_offset", Value::from("one"), "steps_offset"),
        ("clip_sample", Value::from(1), "clip_sample"),
        ("num_train_timesteps", Value::from(0), "num_train_timesteps"),
        (
            "trained_betas",
            Value::from(vec![0.1, 0.2]),
            "trained_betas",
        ),
        ("variance_type", Value::from("fixed_small"), "variance_type"),
    ];
    for (key, v, needle) in cases {
        let e = config_with(key, v.clone()).unwrap_err();
        println!("{key} = {v}: {e}");
        assert!(matches!(e, Error::Format(_)), "{key}: {e:?}");
        assert!(e.to_string().contains(needle), "{key}: {e}");
    }
    let mut j = mv_json();
    j.as_object_mut().unwrap().remove("_class_name");
    assert!(DdimConfig::from_json(&j.to_string())
        .unwrap_err()
        .to_string()
        .contains("_class_name"));
    assert!(matches!(
        DdimConfig::from_json("[1]"),
        Err(Error::Format(_))
    ));
    // The image-noising scheduler of the multi-view checkpoint is a DDPMScheduler: refused by name.
    let e = DdimConfig::from_file(Path::new(&golden_path(
        "mv_tiny/image_noising_scheduler/scheduler_config.json",
    )))
    .unwrap_err();
    assert!(e.to_string().contains("DDPMScheduler"), "{e}");

    let mut s = scheduler(MV_CONFIG);
    for n in [0usize, 1001] {
        let e = s.set_timesteps(n).unwrap_err();
        assert!(
            matches!(e, Error::InvalidArgument(_)) && e.to_string().contains(&n.to_string()),
            "{e}"
        );
    }
    // leading spacing with steps_offset 1 and 1000 steps reaches timestep 1000 (diffusers fails later).
    let e = s.set_timesteps(1000).unwrap_err();
    assert!(e.to_string().contains("timestep 1000"), "{e}");
    assert!(
        s.step_numbers(1, 0.0).is_err(),
        "a step before set_timesteps"
    );
}

fn config(schedule: &str, spacing: &str, offset: i64) -> DdimConfig {
    let mut j = mv_json();
    j["beta_schedule"] = Value::from(schedule);
    j["timestep_spacing"] = Value::from(spacing);
    j["steps_offset"] = Value::from(offset);
    DdimConfig::from_json(&j.to_string()).unwrap()
}

/// f64 product of `1 - beta`.
fn cumprod64(betas: &[f64]) -> Vec<f64> {
    let mut acc = 1.0;
    betas
        .iter()
        .map(|b| {
            acc *= 1.0 - b;
            acc
        })
        .collect()
}

#[test]
fn ddim_beta_schedules_match_closed_forms() {
    let t = 1000usize;
    let (b0, b1) = (0.00085f64, 0.012f64);
    let lin: Vec<f64> = (0..t)
        .map(|i| b0 + (b1 - b0) * i as f64 / (t - 1) as f64)
        .collect();
    let sq: Vec<f64> = (0..t)
        .map(|i| (b0.sqrt() + (b1.sqrt() - b0.sqrt()) * i as f64 / (t - 1) as f64).powi(2))
        .collect();
    let abar = |x: f64| {
        ((x + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
            .cos()
            .powi(2)
    };
    let cos: Vec<f64> = (0..t)
        .map(|i| (1.0 - abar((i + 1) as f64 / t as f64) / abar(i as f64 / t as f64)).min(0.999))
        .collect();
    for (name, want) in [
        ("linear", &lin),
        ("scaled_linear", &sq),
        ("squaredcos_cap_v2", &cos),
    ] {
        let s = Ddim::new(config(name, "leading", 1)).unwrap();
        let eb = s
            .betas()
            .iter()
            .zip(want.iter())
            .map(|(g, w)| ((*g as f64 - w) / w).abs())
            .fold(0.0, f64::max);
        let want_ac = cumprod64(want);
        let ea = s
            .alphas_cumprod()
            .iter()
            .zip(&want_ac)
            .map(|(g, w)| ((*g as f64 - w) / w).abs())
            .fold(0.0, f64::max);
        println!("{name}: betas max rel err {eb:.2e}, alphas_cumprod max rel err {ea:.2e} vs f64 closed form");
        // f32 rounding of each beta, accumulated over 1000 factors (each 1 - beta rounded to f32).
        assert!(
            eb <= 5e-6 && ea <= 2e-5,
            "{name}: betas {eb:e}, alphas_cumprod {ea:e}"
        );
        assert_eq!(
            s.final_alpha_cumprod(),
            s.alphas_cumprod()[0],
            "{name}: set_alpha_to_one false"
        );
    }
    // squaredcos_cap_v2 as the reference computed it (the multi-view image-noising DDPMScheduler).
    let want = Golden::open("mv_tiny/case.safetensors").f32("noising_alphas_cumprod");
    let s = Ddim::new(config("squaredcos_cap_v2", "leading", 0)).unwrap();
    let e = max_abs(s.alphas_cumprod(), &want);
    println!("squaredcos_cap_v2 vs the reference's noising alphas_cumprod: max abs {e:.2e}");
    assert!(e <= 1e-7, "squaredcos_cap_v2: {e:e}");
    // clip_sample reaches the kernel's scalars.
    let mut j = mv_json();
    j["clip_sample"] = Value::from(true);
    j["clip_sample_range"] = Value::from(2.5);
    let mut s = Ddim::new(DdimConfig::from_json(&j.to_string()).unwrap()).unwrap();
    s.set_timesteps(3).unwrap();
    assert_eq!(s.coefficients(667, 0.0).unwrap().clip_range, Some(2.5));
    // set_alpha_to_one.
    let mut j = mv_json();
    j["set_alpha_to_one"] = Value::from(true);
    let s = Ddim::new(DdimConfig::from_json(&j.to_string()).unwrap()).unwrap();
    assert_eq!(s.final_alpha_cumprod(), 1.0);
    // Zero terminal SNR: the last alpha product is 0, the first is kept, and sqrt(alphas_cumprod) is an affine
    // map of the original's.
    let orig = Ddim::new(config("scaled_linear", "trailing", 1)).unwrap();
    let z = scheduler(CANON_CONFIG);
    let (o, r) = (orig.alphas_cumprod(), z.alphas_cumprod());
    assert_eq!(r[t - 1], 0.0);
    assert!((r[0] - o[0]).abs() <= 1e-7, "{} {}", r[0], o[0]);
    let (s0, st) = ((o[0] as f64).sqrt(), (o[t - 1] as f64).sqrt());
    let e = (0..t)
        .map(|i| ((r[i] as f64).sqrt() - ((o[i] as f64).sqrt() - st) * s0 / (s0 - st)).abs())
        .fold(0.0, f64::max);
    println!("zero-SNR: sqrt(alphas_cumprod) vs the affine map of the original: max abs {e:.2e}");
    assert!(e <= 1e-6, "zero-SNR affine map {e:e}");
    // Explicit betas replace the schedule.
    let mut j = mv_json();
    j["trained_betas"] = Value::from(lin.clone());
    j["beta_schedule"] = Value::from("scaled_linear");
    let s = Ddim::new(DdimConfig::from_json(&j.to_string()).unwrap()).unwrap();
    assert_eq!(s.betas()[999], lin[999] as f32);
}

/// round(x) with ties to even for a rational p/q (q > 0, p >= 0), in integers.
fn round_half_even(p: i64, q: i64) -> i64 {
    let (f, r) = (p / q, p % q);
    match (2 * r).cmp(&q) {
        std::cmp::Ordering::Less => f,
        std::cmp::Ordering::Greater => f + 1,
        std::cmp::Ordering::Equal => f + (f & 1),
    }
}

/// Whether p/q lies exactly halfway between two integers.
fn is_tie(p: i64, q: i64) -> bool {
    2 * (p % q) == q
}

#[test]
fn ddim_timestep_spacings_match_closed_forms() {
    // Exact rationals, rounded half to even as np.round does. Where the rational is exactly halfway
    // (trailing: T (n - k) / n), NumPy's float `arange` lands a rounding error either side of the tie,
    // so there either neighbour is accepted (and counted).
    let t = 1000i64;
    let (mut checked, mut ties, mut refused) = (0, 0, Vec::new());
    for (spacing, offset) in [
        ("leading", 0i64),
        ("leading", 1),
        ("trailing", 1),
        ("linspace", 1),
    ] {
        let mut s = Ddim::new(config("scaled_linear", spacing, offset)).unwrap();
        for n in 1..=t {
            let want: Vec<(i64, bool)> = (0..n)
                .map(|k| match spacing {
                    "leading" => ((n - 1 - k) * (t / n) + offset, false),
                    "trailing" => (round_half_even(t * (n - k), n) - 1, is_tie(t * (n - k), n)),
                    _ if n == 1 => (0, false),
                    _ => (
                        round_half_even((n - 1 - k) * (t - 1), n - 1),
                        is_tie((n - 1 - k) * (t - 1), n - 1),
                    ),
                })
                .collect();
            let got = match s.set_timesteps(n as usize) {
                Ok(got) => got.to_vec(),
                Err(_) if want.iter().any(|&(x, _)| x >= t) => continue,
                Err(e) if spacing == "trailing" && e.to_string().contains("float arange") => {
                    refused.push(n);
                    continue;
                }
                Err(e) => panic!("{spacing} offset {offset} n {n}: {e}"),
            };
            assert_eq!(
                got.len(),
                want.len(),
                "{spacing} offset {offset} n {n}: count"
            );
            for (k, (&g, &(w, tie))) in got.iter().zip(&want).enumerate() {
                if tie {
                    ties += 1;
                    assert!((g - w).abs() <= 1, "{spacing} n {n} k {k}: {g} vs tie {w}");
                } else {
                    assert_eq!(g, w, "{spacing} offset {offset} n {n} k {k}");
                }
            }
            checked += 1;
        }
    }
    println!(
        "spacings: {checked} (spacing, n) cases equal to the closed forms ({ties} exact ties); trailing refused (n + 1 timesteps) for n in {refused:?}"
    );
    assert!(checked >= 3999 - refused.len() && refused.len() < 100);
    let mut s = Ddim::new(config("scaled_linear", "linspace", 0)).unwrap();
    assert_eq!(s.set_timesteps(3).unwrap(), &[999, 500, 0]);
    // The released n = 40 with trailing spacing: T / n = 25 exactly, no ties.
    let mut s = scheduler(CANON_CONFIG);
    let ts = s.set_timesteps(40).unwrap();
    assert_eq!((ts[0], ts[1], ts[39]), (999, 974, 24));
    assert_eq!(
        config("scaled_linear", "trailing", 0).timestep_spacing,
        TimestepSpacing::Trailing
    );
}

#[test]
fn ddim_step_recovers_the_clean_sample_for_every_prediction_type() {
    // With eta 0, x_t = sqrt(a) x0 + sqrt(1-a) eps and a model that predicts exactly, one step lands on
    // sqrt(a_prev) x0 + sqrt(1-a_prev) eps, whatever the prediction type (f64 here).
    let mut rng = Rng(5);
    for pred in ["epsilon", "sample", "v_prediction"] {
        let mut j = mv_json();
        j["prediction_type"] = Value::from(pred);
        let mut s = Ddim::new(DdimConfig::from_json(&j.to_string()).unwrap()).unwrap();
        s.set_timesteps(10).unwrap();
        for &t in s.timesteps().to_vec().iter() {
            let nums = s.step_numbers(t, 0.0).unwrap();
            let (a, ap) = (nums.alpha_prod_t as f64, nums.alpha_prod_t_prev as f64);
            let n = 257;
            let x0: Vec<f64> = (0..n).map(|_| rng.uniform(-1.0, 1.0) as f64).collect();
            let eps: Vec<f64> = (0..n).map(|_| rng.uniform(-2.0, 2.0) as f64).collect();
            let xt: Vec<f32> = (0..n)
                .map(|i| (a.sqrt() * x0[i] + (1.0 - a).sqrt() * eps[i]) as f32)
                .collect();
            let out: Vec<f32> = (0..n)
                .map(|i| match pred {
                    "epsilon" => eps[i],
                    "sample" => x0[i],
                    _ => a.sqrt() * eps[i] - (1.0 - a).sqrt() * x0[i],
                } as f32)
                .collect();
            let want: Vec<f32> = (0..n)
                .map(|i| (ap.sqrt() * x0[i] + (1.0 - ap).sqrt() * eps[i]) as f32)
                .collect();
            let got = s.step_cpu(t, 0.0, &out, &xt, VarianceNoise::None).unwrap();
            let e = max_abs(&got, &want);
            // Dividing by sqrt(a) (epsilon) or sqrt(1-a) (sample) amplifies f32 rounding where they are small.
            let bound = 2e-6 / a.sqrt().min((1.0 - a).sqrt()) as f32;
            assert!(e <= bound, "{pred} t {t}: max abs {e:e} (bound {bound:e})");
        }
    }
}

#[test]
fn ddim_noise_source_is_deterministic_with_standard_moments() {
    let a = GaussianNoise::new(42).draw(1_000_001);
    assert_eq!(
        a,
        GaussianNoise::new(42).draw(1_000_001),
        "same seed, same draws"
    );
    let b = GaussianNoise::new(43).draw(1000);
    assert_ne!(&a[..1000], &b[..]);
    assert!(a.iter().all(|v| v.is_finite()));
    let n = a.len() as f64;
    let m1 = a.iter().map(|&v| v as f64).sum::<f64>() / n;
    let m2 = a.iter().map(|&v| (v as f64 - m1).powi(2)).sum::<f64>() / n;
    let m3 = a.iter().map(|&v| (v as f64 - m1).powi(3)).sum::<f64>() / n;
    let m4 = a.iter().map(|&v| (v as f64 - m1).powi(4)).sum::<f64>() / n;
    let tail = a.iter().filter(|v| v.abs() > 1.959_964).count() as f64 / n;
    println!(
        "noise: mean {m1:.2e}, var {m2:.5}, skew {m3:.2e}, kurtosis {:.4}, P(|z|>1.96) {tail:.5}",
        m4 / (m2 * m2)
    );
    // Five standard errors: sd(mean) = 1e-3, sd(var) = 1.4e-3, sd(skew) = 2.4e-3, sd(kurt) = 4.9e-3.
    assert!(m1.abs() < 5e-3 && (m2 - 1.0).abs() < 7e-3 && m3.abs() < 1.2e-2);
    assert!((m4 / (m2 * m2) - 3.0).abs() < 2.5e-2 && (tail - 0.05).abs() < 1.1e-3);
    // A seeded step draws the same values a caller would pass.
    let mut s = scheduler(MV_CONFIG);
    s.set_timesteps(3).unwrap();
    let x = vec![0.5f32; 100];
    let mut g = GaussianNoise::new(7);
    let seeded = s
        .step_cpu(667, 1.0, &x, &x, VarianceNoise::Seeded(&mut g))
        .unwrap();
    let z = GaussianNoise::new(7).draw(100);
    assert_eq!(
        seeded,
        s.step_cpu(667, 1.0, &x, &x, VarianceNoise::Given(&z))
            .unwrap()
    );
    assert!(s.step_cpu(667, 1.0, &x, &x, VarianceNoise::None).is_err());
}

#[test]
fn ddim_scheduler_command_prints_config_timesteps_and_alpha_products() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args([
            "scheduler",
            "--config",
            &golden_path(CANON_CONFIG),
            "--steps",
            "3",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needle in [
        "rescale_betas_zero_snr: true",
        "timestep_spacing: trailing",
        "timesteps (3): [999, 666, 332]",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    assert!(
        text.contains("332     -1  0.508349419  0.999149978"),
        "{text}"
    );
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args([
            "scheduler",
            "--config",
            &golden_path(MV_CONFIG),
            "--steps",
            "0",
        ])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("num_inference_steps is 0"));
}

/// The step's scalars evaluated in f64 from the f32 alpha products and rounded once (the alternative to
/// torch's f32 chain that the scheduler uses).
fn coefficients_f64(s: &Ddim, t: i64, eta: f32) -> StepCoefficients {
    let c = s.coefficients(t, eta).unwrap();
    let n = s.step_numbers(t, eta).unwrap();
    let (a, ap) = (n.alpha_prod_t as f64, n.alpha_prod_t_prev as f64);
    let var = (1.0 - ap) / (1.0 - a) * (1.0 - a / ap);
    let std = eta as f64 * var.sqrt();
    StepCoefficients {
        sqrt_alpha_prod_t: a.sqrt() as f32,
        sqrt_beta_prod_t: (1.0 - a).sqrt() as f32,
        sqrt_alpha_prod_t_prev: ap.sqrt() as f32,
        direction: (1.0 - ap - std * std).sqrt() as f32,
        std_dev_t: std as f32,
        ..c
    }
}

#[test]
fn ddim_step_f32_coefficients_reproduce_diffusers_better_than_f64_ones() {
    let (mut same_f32, mut same_f64, mut total) = (0usize, 0usize, 0usize);
    for (s, steps) in golden_steps() {
        for g in &steps {
            let z = g.noise.clone().unwrap_or_default();
            let n = g.latents_in.len();
            for (f64_path, count) in [(false, &mut same_f32), (true, &mut same_f64)] {
                let c = if f64_path {
                    coefficients_f64(&s, g.t, g.eta)
                } else {
                    s.coefficients(g.t, g.eta).unwrap()
                };
                let got = cpu::ddim_step::ddim_step(
                    &c.params(n as u32),
                    &g.latents_in,
                    &g.model_output,
                    &z,
                );
                *count += got
                    .iter()
                    .zip(&g.latents_out)
                    .filter(|(a, b)| a.to_bits() == b.to_bits())
                    .count();
            }
            total += n;
        }
    }
    println!(
        "bitwise equal to diffusers over every golden step: f32 coefficients {same_f32} of {total}, f64-then-cast {same_f64} of {total}"
    );
    assert!(same_f32 > same_f64);
}
