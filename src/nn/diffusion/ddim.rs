//! The DDIM scheduler (diffusers 0.27.2 `DDIMScheduler`), configured from a diffusers
//! `scheduler_config.json`: beta schedules, zero-terminal-SNR rescaling, `alphas_cumprod`, timestep spacing and
//! the step itself (on the CPU, or recorded as the `ddim_step` kernel).
//!
//! The schedule is computed in f32 the way torch computes it (`torch.linspace` in f32, `cumprod` with a double
//! accumulator, f32 square roots of 0-dim tensors), because the released model was sampled with those exact
//! numbers: `tests/ddim_golden.rs` checks `alphas_cumprod` of both reference configurations against the
//! values diffusers produced. Every option is read from the file, none is assumed: the released checkpoints'
//! scheduler files could not be checked when this was written. Options this scheduler does not implement
//! (`thresholding`, another `_class_name`, an unknown key) are refused with the field and value named.
//!
//! Measured against the reference runs: `scaled_linear` alphas_cumprod bitwise equal; after the zero-SNR
//! rescale within 3.6e-7 (a few ulps); the step scalars in f32 (torch's chain) reproduce 84% of the
//! reference's step outputs bitwise, f64-then-rounded scalars 45%, so the f32 chain is what the kernel gets.
//! The remaining differences all trace to square roots: the reference machine's torch f32 `sqrt` is not
//! always correctly rounded (moving 162 of the 1000 square roots of the rescale by one ulp reproduces 993 of
//! its 1000 values; at the mv_tiny step t = 667 exactly the two square-root scalars are one ulp above the
//! IEEE value), which an IEEE `sqrt` here cannot follow.

use super::noise::GaussianNoise;
use crate::gpu::{Budget, Gpu, Recorder, Tensor};
use crate::kernels::cpu;
use crate::kernels::ddim_step::{record_ddim_step, Prediction, StepCoefficients};
use crate::{Error, Result};
use serde_json::{Map, Value};
use std::fmt;
use std::path::Path;
use std::sync::Arc;

/// How the betas are laid out over the training timesteps (`beta_schedule`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BetaSchedule {
    /// `linear`: `linspace(beta_start, beta_end, T)`.
    Linear,
    /// `scaled_linear`: `linspace(sqrt(beta_start), sqrt(beta_end), T)^2` (Stable Diffusion).
    ScaledLinear,
    /// `squaredcos_cap_v2`: the Glide cosine schedule, `1 - abar(t2)/abar(t1)` capped at 0.999.
    SquaredcosCapV2,
}

/// How `set_timesteps` spreads the inference steps over the training timesteps (`timestep_spacing`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimestepSpacing {
    /// `leading`: `k * (T // n) + steps_offset`, descending.
    Leading,
    /// `trailing`: `round(T - k * T / n) - 1`, descending (no offset).
    Trailing,
    /// `linspace`: `round(linspace(0, T - 1, n))`, descending (no offset).
    Linspace,
}

/// A parsed `scheduler_config.json` of a `DDIMScheduler`. Missing keys take diffusers 0.27.2's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct DdimConfig {
    /// `num_train_timesteps` (T).
    pub num_train_timesteps: usize,
    /// `beta_start`.
    pub beta_start: f64,
    /// `beta_end`.
    pub beta_end: f64,
    /// `beta_schedule` (ignored when `trained_betas` is given, as in diffusers).
    pub beta_schedule: BetaSchedule,
    /// `trained_betas`: explicit betas (T values), used instead of the schedule.
    pub trained_betas: Option<Vec<f64>>,
    /// `clip_sample`: clamp the predicted clean sample to `[-clip_sample_range, clip_sample_range]`.
    pub clip_sample: bool,
    /// `clip_sample_range`.
    pub clip_sample_range: f64,
    /// `set_alpha_to_one`: the alpha product before timestep 0 is 1 (else `alphas_cumprod[0]`).
    pub set_alpha_to_one: bool,
    /// `steps_offset` (added by `leading` spacing only, as in diffusers).
    pub steps_offset: i64,
    /// `prediction_type`.
    pub prediction_type: Prediction,
    /// `dynamic_thresholding_ratio` (read for completeness; `thresholding` is refused).
    pub dynamic_thresholding_ratio: f64,
    /// `sample_max_value` (read for completeness; `thresholding` is refused).
    pub sample_max_value: f64,
    /// `timestep_spacing`.
    pub timestep_spacing: TimestepSpacing,
    /// `rescale_betas_zero_snr`: rescale the schedule to zero terminal SNR (Lin et al. 2023, Algorithm 1).
    pub rescale_betas_zero_snr: bool,
    /// `_diffusers_version`, when present (informational).
    pub diffusers_version: Option<String>,
}

impl Default for DdimConfig {
    /// diffusers 0.27.2's `DDIMScheduler()` defaults.
    fn default() -> DdimConfig {
        DdimConfig {
            num_train_timesteps: 1000,
            beta_start: 0.0001,
            beta_end: 0.02,
            beta_schedule: BetaSchedule::Linear,
            trained_betas: None,
            clip_sample: true,
            clip_sample_range: 1.0,
            set_alpha_to_one: true,
            steps_offset: 0,
            prediction_type: Prediction::Epsilon,
            dynamic_thresholding_ratio: 0.995,
            sample_max_value: 1.0,
            timestep_spacing: TimestepSpacing::Leading,
            rescale_betas_zero_snr: false,
            diffusers_version: None,
        }
    }
}

fn bad(key: &str, v: &Value, want: &str) -> Error {
    Error::format(format!("scheduler config: `{key}` is {v}, expected {want}"))
}

fn get_f64(m: &Map<String, Value>, key: &str, dflt: f64) -> Result<f64> {
    match m.get(key) {
        None => Ok(dflt),
        Some(v) => v
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad(key, v, "a finite number")),
    }
}

fn get_bool(m: &Map<String, Value>, key: &str, dflt: bool) -> Result<bool> {
    match m.get(key) {
        None => Ok(dflt),
        Some(v) => v.as_bool().ok_or_else(|| bad(key, v, "true or false")),
    }
}

fn get_i64(m: &Map<String, Value>, key: &str, dflt: i64) -> Result<i64> {
    match m.get(key) {
        None => Ok(dflt),
        Some(v) => v.as_i64().ok_or_else(|| bad(key, v, "an integer")),
    }
}

fn get_str<'m>(m: &'m Map<String, Value>, key: &str, dflt: &'m str) -> Result<&'m str> {
    match m.get(key) {
        None => Ok(dflt),
        Some(v) => v.as_str().ok_or_else(|| bad(key, v, "a string")),
    }
}

/// The keys `DDIMScheduler.__init__` takes in diffusers 0.27.2.
const KNOWN_KEYS: [&str; 15] = [
    "num_train_timesteps",
    "beta_start",
    "beta_end",
    "beta_schedule",
    "trained_betas",
    "clip_sample",
    "set_alpha_to_one",
    "steps_offset",
    "prediction_type",
    "thresholding",
    "dynamic_thresholding_ratio",
    "clip_sample_range",
    "sample_max_value",
    "timestep_spacing",
    "rescale_betas_zero_snr",
];

impl DdimConfig {
    /// Parses the text of a `scheduler_config.json`. Refuses (with [`Error::Format`] naming the key and its
    /// value) another `_class_name`, a missing `_class_name`, a key `DDIMScheduler` does not take, a value of
    /// the wrong type, an unknown `beta_schedule` / `prediction_type` / `timestep_spacing`, and
    /// `thresholding: true` (not implemented).
    pub fn from_json(text: &str) -> Result<DdimConfig> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| Error::format(format!("scheduler config: not JSON: {e}")))?;
        let Value::Object(m) = v else {
            return Err(Error::format(format!(
                "scheduler config: expected a JSON object, got {v}"
            )));
        };
        match m.get("_class_name") {
            Some(Value::String(s)) if s == "DDIMScheduler" => {}
            Some(other) => {
                return Err(Error::format(format!(
                "scheduler config: `_class_name` is {other}; only \"DDIMScheduler\" is implemented"
            )))
            }
            None => {
                return Err(Error::format(
                    "scheduler config: no `_class_name` (expected \"DDIMScheduler\")",
                ))
            }
        }
        for k in m.keys() {
            if !k.starts_with('_') && !KNOWN_KEYS.contains(&k.as_str()) {
                return Err(Error::format(format!(
                    "scheduler config: unknown key `{k}` (value {}); DDIMScheduler 0.27.2 has no such option",
                    m[k]
                )));
            }
        }
        let d = DdimConfig::default();
        let t = get_i64(&m, "num_train_timesteps", d.num_train_timesteps as i64)?;
        if !(1..=1_000_000).contains(&t) {
            return Err(Error::format(format!(
                "scheduler config: `num_train_timesteps` is {t}, expected 1..=1000000"
            )));
        }
        let beta_schedule = match get_str(&m, "beta_schedule", "linear")? {
            "linear" => BetaSchedule::Linear,
            "scaled_linear" => BetaSchedule::ScaledLinear,
            "squaredcos_cap_v2" => BetaSchedule::SquaredcosCapV2,
            other => {
                return Err(Error::format(format!(
                    "scheduler config: `beta_schedule` is \"{other}\"; implemented: linear, scaled_linear, squaredcos_cap_v2"
                )))
            }
        };
        let prediction_type = match get_str(&m, "prediction_type", "epsilon")? {
            "epsilon" => Prediction::Epsilon,
            "sample" => Prediction::Sample,
            "v_prediction" => Prediction::V,
            other => {
                return Err(Error::format(format!(
                    "scheduler config: `prediction_type` is \"{other}\"; expected epsilon, sample or v_prediction"
                )))
            }
        };
        let timestep_spacing = match get_str(&m, "timestep_spacing", "leading")? {
            "leading" => TimestepSpacing::Leading,
            "trailing" => TimestepSpacing::Trailing,
            "linspace" => TimestepSpacing::Linspace,
            other => {
                return Err(Error::format(format!(
                    "scheduler config: `timestep_spacing` is \"{other}\"; expected leading, trailing or linspace"
                )))
            }
        };
        if get_bool(&m, "thresholding", false)? {
            return Err(Error::format(
                "scheduler config: `thresholding` is true; dynamic thresholding is not implemented",
            ));
        }
        let trained_betas = match m.get("trained_betas") {
            None | Some(Value::Null) => None,
            Some(Value::Array(a)) => {
                let betas: Option<Vec<f64>> = a.iter().map(|x| x.as_f64()).collect();
                let betas =
                    betas.ok_or_else(|| bad("trained_betas", &m["trained_betas"], "numbers"))?;
                if betas.len() != t as usize {
                    return Err(Error::format(format!(
                        "scheduler config: `trained_betas` has {} values, `num_train_timesteps` is {t}",
                        betas.len()
                    )));
                }
                Some(betas)
            }
            Some(v) => return Err(bad("trained_betas", v, "null or an array of numbers")),
        };
        let clip_sample_range = get_f64(&m, "clip_sample_range", d.clip_sample_range)?;
        if clip_sample_range < 0.0 {
            return Err(Error::format(format!(
                "scheduler config: `clip_sample_range` is {clip_sample_range}, expected >= 0"
            )));
        }
        Ok(DdimConfig {
            num_train_timesteps: t as usize,
            beta_start: get_f64(&m, "beta_start", d.beta_start)?,
            beta_end: get_f64(&m, "beta_end", d.beta_end)?,
            beta_schedule,
            trained_betas,
            clip_sample: get_bool(&m, "clip_sample", d.clip_sample)?,
            clip_sample_range,
            set_alpha_to_one: get_bool(&m, "set_alpha_to_one", d.set_alpha_to_one)?,
            steps_offset: get_i64(&m, "steps_offset", d.steps_offset)?,
            prediction_type,
            dynamic_thresholding_ratio: get_f64(
                &m,
                "dynamic_thresholding_ratio",
                d.dynamic_thresholding_ratio,
            )?,
            sample_max_value: get_f64(&m, "sample_max_value", d.sample_max_value)?,
            timestep_spacing,
            rescale_betas_zero_snr: get_bool(&m, "rescale_betas_zero_snr", false)?,
            diffusers_version: m
                .get("_diffusers_version")
                .and_then(|v| v.as_str())
                .map(str::to_owned),
        })
    }

    /// Reads and parses a `scheduler_config.json` file.
    pub fn from_file(path: &Path) -> Result<DdimConfig> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Io(format!("{}: {e}", path.display())))?;
        DdimConfig::from_json(&text).map_err(|e| match e {
            Error::Format(m) => Error::Format(format!("{}: {m}", path.display())),
            other => other,
        })
    }
}

impl fmt::Display for DdimConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let schedule = match self.beta_schedule {
            BetaSchedule::Linear => "linear",
            BetaSchedule::ScaledLinear => "scaled_linear",
            BetaSchedule::SquaredcosCapV2 => "squaredcos_cap_v2",
        };
        let prediction = match self.prediction_type {
            Prediction::Epsilon => "epsilon",
            Prediction::Sample => "sample",
            Prediction::V => "v_prediction",
        };
        let spacing = match self.timestep_spacing {
            TimestepSpacing::Leading => "leading",
            TimestepSpacing::Trailing => "trailing",
            TimestepSpacing::Linspace => "linspace",
        };
        writeln!(f, "_class_name: DDIMScheduler")?;
        if let Some(v) = &self.diffusers_version {
            writeln!(f, "_diffusers_version: {v}")?;
        }
        writeln!(f, "num_train_timesteps: {}", self.num_train_timesteps)?;
        writeln!(f, "beta_start: {}", self.beta_start)?;
        writeln!(f, "beta_end: {}", self.beta_end)?;
        writeln!(f, "beta_schedule: {schedule}")?;
        match &self.trained_betas {
            None => writeln!(f, "trained_betas: null")?,
            Some(b) => writeln!(
                f,
                "trained_betas: {} values (used instead of beta_schedule)",
                b.len()
            )?,
        }
        writeln!(f, "rescale_betas_zero_snr: {}", self.rescale_betas_zero_snr)?;
        writeln!(f, "prediction_type: {prediction}")?;
        writeln!(f, "timestep_spacing: {spacing}")?;
        writeln!(f, "steps_offset: {}", self.steps_offset)?;
        writeln!(f, "set_alpha_to_one: {}", self.set_alpha_to_one)?;
        writeln!(f, "clip_sample: {}", self.clip_sample)?;
        writeln!(f, "clip_sample_range: {}", self.clip_sample_range)?;
        writeln!(f, "thresholding: false")?;
        writeln!(
            f,
            "dynamic_thresholding_ratio: {}",
            self.dynamic_thresholding_ratio
        )?;
        write!(f, "sample_max_value: {}", self.sample_max_value)
    }
}

/// `torch.linspace(start, end, steps, dtype=float32)` on the CPU, value for value: f32 endpoints and step,
/// the first half counted from the start and the second from the end (ATen's loop), each value one fused
/// multiply-add (the compiler contracts ATen's `start + step * idx`; without the fusion 121 of the 1000
/// `scaled_linear` alphas_cumprod of the reference differ by one ulp, with it none).
fn torch_linspace_f32(start: f64, end: f64, steps: usize) -> Vec<f32> {
    let (s, e) = (start as f32, end as f32);
    if steps == 1 {
        return vec![s];
    }
    let step = (e - s) / (steps - 1) as f32;
    let half = steps / 2;
    (0..steps)
        .map(|i| {
            if i < half {
                step.mul_add(i as f32, s)
            } else {
                (-step).mul_add((steps - i - 1) as f32, e)
            }
        })
        .collect()
}

/// `torch.cumprod` of an f32 tensor on the CPU: a double accumulator, each prefix rounded to f32.
fn torch_cumprod_f32(x: &[f32]) -> Vec<f32> {
    let mut acc = 1.0f64;
    x.iter()
        .map(|&v| {
            acc *= v as f64;
            acc as f32
        })
        .collect()
}

/// The Glide cosine schedule in f64 (Python floats), rounded to f32 (`torch.tensor(betas, float32)`).
fn squaredcos_cap_v2(t: usize) -> Vec<f32> {
    let abar = |x: f64| {
        ((x + 0.008) / 1.008 * std::f64::consts::PI / 2.0)
            .cos()
            .powi(2)
    };
    (0..t)
        .map(|i| {
            let t1 = i as f64 / t as f64;
            let t2 = (i + 1) as f64 / t as f64;
            (1.0 - abar(t2) / abar(t1)).min(0.999) as f32
        })
        .collect()
}

/// diffusers' `rescale_zero_terminal_snr`, in f32 as torch runs it: shift and scale `sqrt(alphas_cumprod)`
/// so the last is 0 and the first unchanged, then back to betas.
fn rescale_zero_terminal_snr(betas: &[f32]) -> Vec<f32> {
    let alphas: Vec<f32> = betas.iter().map(|b| 1.0 - b).collect();
    let ac = torch_cumprod_f32(&alphas);
    let mut s: Vec<f32> = ac.iter().map(|a| a.sqrt()).collect();
    let (s0, st) = (s[0], s[s.len() - 1]);
    let scale = s0 / (s0 - st);
    for v in &mut s {
        *v -= st;
    }
    for v in &mut s {
        *v *= scale;
    }
    let abar: Vec<f32> = s.iter().map(|v| v * v).collect();
    let mut out = Vec::with_capacity(abar.len());
    out.push(1.0 - abar[0]);
    for i in 1..abar.len() {
        out.push(1.0 - abar[i] / abar[i - 1]);
    }
    out
}

/// NumPy's `np.arange(start, stop, step)` for floats: `ceil((stop - start) / step)` values
/// `start + i * delta`, `delta = (start + step) - start`.
fn numpy_arange_f64(start: f64, stop: f64, step: f64) -> Vec<f64> {
    let len = ((stop - start) / step).ceil().max(0.0) as usize;
    let delta = (start + step) - start;
    (0..len).map(|i| start + i as f64 * delta).collect()
}

/// NumPy's `np.linspace(start, stop, num)`: `i * step + start`, the last value exactly `stop`.
fn numpy_linspace_f64(start: f64, stop: f64, num: usize) -> Vec<f64> {
    if num == 1 {
        return vec![start];
    }
    let step = (stop - start) / (num - 1) as f64;
    let mut v: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
    v[num - 1] = stop;
    v
}

/// The numbers of one step, as `stdgen scheduler` prints them and diffusers computes them (f32).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepNumbers {
    /// The timestep.
    pub t: i64,
    /// `t - T // n` (diffusers' previous timestep, not the next entry of `timesteps`).
    pub prev_t: i64,
    /// `alphas_cumprod[t]`.
    pub alpha_prod_t: f32,
    /// `alphas_cumprod[prev_t]`, or the final alpha product when `prev_t < 0`.
    pub alpha_prod_t_prev: f32,
    /// `(1 - a_prev) / (1 - a) * (1 - a / a_prev)`.
    pub variance: f32,
    /// `eta * sqrt(variance)`.
    pub std_dev_t: f32,
}

/// Where the variance noise of a step with `eta > 0` comes from.
pub enum VarianceNoise<'n> {
    /// No noise (only valid with `eta == 0`).
    None,
    /// The caller's draws (one per value).
    Given(&'n [f32]),
    /// Draws from a seeded source.
    Seeded(&'n mut GaussianNoise),
}

/// A DDIM scheduler: the schedule of a [`DdimConfig`] and, after [`Ddim::set_timesteps`], the timesteps.
#[derive(Debug, Clone)]
pub struct Ddim {
    config: DdimConfig,
    betas: Vec<f32>,
    alphas_cumprod: Vec<f32>,
    final_alpha_cumprod: f32,
    timesteps: Vec<i64>,
    num_inference_steps: usize,
}

impl Ddim {
    /// Builds the schedule (betas, zero-SNR rescaling, `alphas_cumprod`) of `config`.
    pub fn new(config: DdimConfig) -> Result<Ddim> {
        let t = config.num_train_timesteps;
        let mut betas = match (&config.trained_betas, config.beta_schedule) {
            (Some(b), _) => b.iter().map(|&x| x as f32).collect(),
            (None, BetaSchedule::Linear) => {
                torch_linspace_f32(config.beta_start, config.beta_end, t)
            }
            (None, BetaSchedule::ScaledLinear) => {
                torch_linspace_f32(config.beta_start.sqrt(), config.beta_end.sqrt(), t)
                    .into_iter()
                    .map(|b| b * b)
                    .collect()
            }
            (None, BetaSchedule::SquaredcosCapV2) => squaredcos_cap_v2(t),
        };
        if config.rescale_betas_zero_snr {
            if t < 2 {
                return Err(Error::format(
                    "scheduler config: `rescale_betas_zero_snr` needs num_train_timesteps >= 2",
                ));
            }
            betas = rescale_zero_terminal_snr(&betas);
        }
        let alphas: Vec<f32> = betas.iter().map(|b| 1.0 - b).collect();
        let alphas_cumprod = torch_cumprod_f32(&alphas);
        let final_alpha_cumprod = if config.set_alpha_to_one {
            1.0
        } else {
            alphas_cumprod[0]
        };
        Ok(Ddim {
            config,
            betas,
            alphas_cumprod,
            final_alpha_cumprod,
            timesteps: Vec::new(),
            num_inference_steps: 0,
        })
    }

    /// Reads `scheduler_config.json` at `path` and builds its schedule.
    pub fn from_file(path: &Path) -> Result<Ddim> {
        Ddim::new(DdimConfig::from_file(path)?)
    }

    /// The configuration.
    pub fn config(&self) -> &DdimConfig {
        &self.config
    }

    /// The betas (after rescaling, when configured).
    pub fn betas(&self) -> &[f32] {
        &self.betas
    }

    /// `alphas_cumprod` (T values, f32 as diffusers computes them).
    pub fn alphas_cumprod(&self) -> &[f32] {
        &self.alphas_cumprod
    }

    /// The alpha product used before timestep 0 (1, or `alphas_cumprod[0]` without `set_alpha_to_one`).
    pub fn final_alpha_cumprod(&self) -> f32 {
        self.final_alpha_cumprod
    }

    /// The timesteps of the last [`Ddim::set_timesteps`] (empty before).
    pub fn timesteps(&self) -> &[i64] {
        &self.timesteps
    }

    /// Sets the inference timesteps for `num_inference_steps` steps, spaced as configured. Refuses 0, more
    /// than `num_train_timesteps`, a spacing and offset that put a timestep outside `0..T` (diffusers fails
    /// later with an index error), and the step counts for which trailing spacing yields one timestep too
    /// many (diffusers then silently steps at t = -1).
    pub fn set_timesteps(&mut self, num_inference_steps: usize) -> Result<&[i64]> {
        let t = self.config.num_train_timesteps;
        let n = num_inference_steps;
        if n == 0 || n > t {
            return Err(Error::invalid(format!(
                "num_inference_steps is {n}; expected 1..={t} (num_train_timesteps)"
            )));
        }
        let ts: Vec<i64> = match self.config.timestep_spacing {
            TimestepSpacing::Leading => {
                let ratio = (t / n) as i64;
                (0..n as i64)
                    .rev()
                    .map(|k| k * ratio + self.config.steps_offset)
                    .collect()
            }
            TimestepSpacing::Trailing => {
                let ratio = t as f64 / n as f64;
                numpy_arange_f64(t as f64, 0.0, -ratio)
                    .into_iter()
                    .map(|x| x.round_ties_even() as i64 - 1)
                    .collect()
            }
            TimestepSpacing::Linspace => numpy_linspace_f64(0.0, (t - 1) as f64, n)
                .into_iter()
                .rev()
                .map(|x| x.round_ties_even() as i64)
                .collect(),
        };
        if ts.len() != n {
            // np.arange(T, 0, -T/n) counts ceil(T / (T/n)) values, n + 1 where the quotient rounds above n
            // (e.g. T 1000, n 61); diffusers then steps at t = -1, which indexes the last alpha product.
            return Err(Error::invalid(format!(
                "num_inference_steps {n} with trailing spacing: diffusers' float arange gives {} timesteps (the last {}); choose another step count",
                ts.len(),
                ts[ts.len() - 1]
            )));
        }
        if let Some(bad) = ts.iter().find(|&&x| x < 0 || x >= t as i64) {
            return Err(Error::invalid(format!(
                "num_inference_steps {n} with this spacing and steps_offset {} gives timestep {bad}, outside 0..{t}",
                self.config.steps_offset
            )));
        }
        self.timesteps = ts;
        self.num_inference_steps = n;
        Ok(&self.timesteps)
    }

    fn check_t(&self, t: i64) -> Result<()> {
        if self.num_inference_steps == 0 {
            return Err(Error::invalid("ddim: set_timesteps must run before a step"));
        }
        if t < 0 || t >= self.config.num_train_timesteps as i64 {
            return Err(Error::invalid(format!(
                "ddim: timestep {t} outside 0..{}",
                self.config.num_train_timesteps
            )));
        }
        Ok(())
    }

    /// The numbers of the step at timestep `t` with `eta` (f32, in torch's order of operations).
    pub fn step_numbers(&self, t: i64, eta: f32) -> Result<StepNumbers> {
        self.check_t(t)?;
        if !(eta >= 0.0 && eta.is_finite()) {
            return Err(Error::invalid(format!("ddim: eta is {eta}; expected >= 0")));
        }
        let prev_t = t - (self.config.num_train_timesteps / self.num_inference_steps) as i64;
        let a = self.alphas_cumprod[t as usize];
        let ap = if prev_t >= 0 {
            self.alphas_cumprod[prev_t as usize]
        } else {
            self.final_alpha_cumprod
        };
        let beta_prod_t = 1.0 - a;
        let beta_prod_t_prev = 1.0 - ap;
        let variance = (beta_prod_t_prev / beta_prod_t) * (1.0 - a / ap);
        Ok(StepNumbers {
            t,
            prev_t,
            alpha_prod_t: a,
            alpha_prod_t_prev: ap,
            variance,
            std_dev_t: eta * variance.sqrt(),
        })
    }

    /// The kernel's scalars for the step at timestep `t` with `eta`.
    pub fn coefficients(&self, t: i64, eta: f32) -> Result<StepCoefficients> {
        let s = self.step_numbers(t, eta)?;
        let std = s.std_dev_t;
        Ok(StepCoefficients {
            prediction: self.config.prediction_type,
            sqrt_alpha_prod_t: s.alpha_prod_t.sqrt(),
            sqrt_beta_prod_t: (1.0 - s.alpha_prod_t).sqrt(),
            sqrt_alpha_prod_t_prev: s.alpha_prod_t_prev.sqrt(),
            direction: (1.0 - s.alpha_prod_t_prev - std * std).sqrt(),
            std_dev_t: std,
            add_noise: eta > 0.0,
            clip_range: self
                .config
                .clip_sample
                .then_some(self.config.clip_sample_range as f32),
        })
    }

    /// One step on the CPU: the latents of the previous timestep from `sample` (the latents at `t`) and
    /// `model_output`. With `eta > 0` the variance noise comes from `noise` (refused when `None`).
    pub fn step_cpu(
        &self,
        t: i64,
        eta: f32,
        model_output: &[f32],
        sample: &[f32],
        noise: VarianceNoise<'_>,
    ) -> Result<Vec<f32>> {
        let c = self.coefficients(t, eta)?;
        let n = sample.len();
        if model_output.len() != n {
            return Err(Error::invalid(format!(
                "ddim: model output has {} values, sample {n}",
                model_output.len()
            )));
        }
        let drawn;
        let z: &[f32] = match (c.add_noise, noise) {
            (false, _) => &[],
            (true, VarianceNoise::Given(z)) if z.len() == n => z,
            (true, VarianceNoise::Given(z)) => {
                return Err(Error::invalid(format!(
                    "ddim: variance noise has {} values, sample {n}",
                    z.len()
                )))
            }
            (true, VarianceNoise::Seeded(g)) => {
                drawn = g.draw(n);
                &drawn
            }
            (true, VarianceNoise::None) => {
                return Err(Error::invalid(format!(
                    "ddim: eta {eta} > 0 needs variance noise (none given)"
                )))
            }
        };
        let n32 = u32::try_from(n)
            .map_err(|_| Error::OverBudget(format!("ddim: {n} values exceed u32 indexing")))?;
        Ok(cpu::ddim_step::ddim_step(
            &c.params(n32),
            sample,
            model_output,
            z,
        ))
    }

    /// Records one step on the GPU (`ddim_step` kernel); `out` may be `sample`. With `eta > 0`, `noise` is
    /// required (see [`draw_noise_tensor`] for seeded draws).
    #[allow(clippy::too_many_arguments)]
    pub fn record_step<'a>(
        &self,
        rec: &mut Recorder<'a>,
        t: i64,
        eta: f32,
        model_output: &'a Tensor,
        sample: &'a Tensor,
        noise: Option<&'a Tensor>,
        out: &'a Tensor,
    ) -> Result<()> {
        let c = self.coefficients(t, eta)?;
        record_ddim_step(rec, &c, sample, model_output, noise, out)
    }
}

/// A device tensor of `shape` filled with the next draws of `noise`.
pub fn draw_noise_tensor(
    gpu: &Gpu,
    budget: &Arc<Budget>,
    noise: &mut GaussianNoise,
    shape: &[usize],
) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    Tensor::from_slice(gpu, budget, "ddim variance noise", shape, &noise.draw(n))
}
