//! The StdGEN++ face adapter (`Branch::Adapter`) loaded from its OWN file: a safetensors holding only the
//! `transformer.*_lora_A/_B` tensors, with random factors unlike the main file's, with and without the
//! `stdgen_config` metadata. Checks the GPU adapter branch against the CPU reference, that the adapter is
//! actually used and leaves the main branch untouched, the refusals of malformed adapters, and the CLI's
//! `trace --branch face`.

mod support;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use stdgen::gpu::Gpu;
use stdgen::nn::config::{LORA_MERGED_KEY, METADATA_KEY};
use stdgen::nn::model::Model;
use stdgen::nn::reference::CpuModel;
use stdgen::nn::weights::Weights;
use stdgen::nn::Branch;
use stdgen::pipeline::load_model;
use stdgen::Error;
use support::gpu::{with_gpu, Rng};
use support::{golden_path, rel_err, tiny_config, tiny_weights, Golden};

const CASE: &str = "slrm_tiny/case.safetensors";
/// Relative L2 error allowed between GPU and CPU (or golden) planes, as in the golden tests. Measured: 4.1e-7
/// (GPU face branch vs CPU), 5.0e-7 (GPU body vs golden).
const REL_TOL: f64 = 2e-6;
/// The adapter branch must move the planes at least this much (relative L2) away from the main branch.
const MIN_BRANCH_DIFF: f64 = 1e-3;
/// Grid of the CLI traces: small, the planes do not depend on it.
const TRACE_GRID: &str = "4x4x6";

/// One f32 tensor to write.
#[derive(Clone)]
struct T {
    name: String,
    shape: Vec<usize>,
    data: Vec<f32>,
}

/// Writes `tensors` as f32 safetensors with optional `__metadata__`.
fn write_st(path: &Path, tensors: &[T], meta: Option<HashMap<String, String>>) {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|t| t.data.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .zip(&bytes)
        .map(|(t, b)| {
            (
                t.name.clone(),
                TensorView::new(Dtype::F32, t.shape.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::serialize_to_file(views, meta, path).unwrap();
}

/// Every tensor of a safetensors file (all F32) and its `__metadata__`.
fn read_st(path: &Path) -> (Vec<T>, HashMap<String, String>) {
    let bytes = std::fs::read(path).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut names: Vec<String> = st.names().into_iter().map(String::from).collect();
    names.sort();
    let tensors = names
        .into_iter()
        .map(|name| {
            let t = st.tensor(&name).unwrap();
            assert_eq!(t.dtype(), Dtype::F32, "{name}");
            T {
                shape: t.shape().to_vec(),
                data: t
                    .data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
                name,
            }
        })
        .collect();
    (tensors, meta.metadata().clone().unwrap_or_default())
}

/// Runs the built CLI.
fn stdgen(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(args)
        .output()
        .unwrap()
}

/// `stdgen convert` of the tiny checkpoint (with its config), optionally with `--merge-lora`.
fn cli_convert(out: &Path, merge: bool) {
    let (pth, cfg) = (
        golden_path("slrm_tiny/weights.pth"),
        golden_path("slrm_tiny/config.json"),
    );
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "convert".as_ref(),
        pth.as_ref(),
        out.as_os_str(),
        "--config".as_ref(),
        cfg.as_ref(),
    ];
    if merge {
        args.push("--merge-lora".as_ref());
    }
    let r = stdgen(&args);
    assert!(
        r.status.success(),
        "convert: {}",
        String::from_utf8_lossy(&r.stderr)
    );
}

/// Files shared by the tests, made once per test process.
struct Fixture {
    dir: PathBuf,
    /// The tiny weights as `stdgen convert` writes them (LoRA unmerged, `stdgen_config` metadata).
    main: PathBuf,
    /// The same with `--merge-lora`.
    merged: PathBuf,
    /// The face adapter without metadata (borrows the base model's config).
    plain: PathBuf,
    /// The same tensors with the main file's `stdgen_config` metadata.
    with_meta: PathBuf,
    /// The adapter's tensors, sorted by name.
    adapter: Vec<T>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        // Cargo's scratch folder for integration tests (inside the target dir), emptied on every run.
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("face_adapter");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let main = dir.join("tiny.safetensors");
        let merged = dir.join("tiny-merged.safetensors");
        cli_convert(&main, false);
        cli_convert(&merged, true);
        let (main_tensors, main_meta) = read_st(&main);
        assert_eq!(
            main_meta.get(LORA_MERGED_KEY).map(String::as_str),
            Some("false")
        );
        assert_eq!(
            Weights::open(&main).unwrap().config(),
            &tiny_config(),
            "the converted file carries the tiny config"
        );

        // Every LoRA name/shape of the main file, with fresh factors of the golden ones' scale (their std is
        // ~0.3; uniform [-0.5, 0.5) has std 0.29).
        let mut rng = Rng(0xFACE_ADA9_7E57);
        let adapter: Vec<T> = main_tensors
            .iter()
            .filter(|t| t.name.contains("_lora_"))
            .map(|t| T {
                name: t.name.clone(),
                shape: t.shape.clone(),
                data: t.data.iter().map(|_| rng.uniform(-0.5, 0.5)).collect(),
            })
            .collect();
        let cfg = tiny_config();
        let mut want: Vec<String> = cfg
            .lora_targets()
            .into_iter()
            .flat_map(|t| [t.a, t.b])
            .collect();
        want.sort();
        let have: Vec<String> = adapter.iter().map(|t| t.name.clone()).collect();
        assert_eq!(have, want, "adapter names = the config's LoRA factors");
        assert_eq!(adapter.len(), 12 * cfg.transformer_layers);

        let plain = dir.join("face-plain.safetensors");
        let with_meta = dir.join("face-meta.safetensors");
        write_st(&plain, &adapter, None);
        let meta = HashMap::from([(METADATA_KEY.to_string(), main_meta[METADATA_KEY].clone())]);
        write_st(&with_meta, &adapter, Some(meta));
        Fixture {
            dir,
            main,
            merged,
            plain,
            with_meta,
            adapter,
        }
    })
}

/// A LoRA update in f64: `scale * B @ A` for `A [r, in]`, `B [out, r]`.
fn delta(a: &T, b: &T, scale: f64) -> Vec<f64> {
    let (r, inp, out) = (a.shape[0], a.shape[1], b.shape[0]);
    assert_eq!(b.shape[1], r);
    let mut d = vec![0f64; out * inp];
    for o in 0..out {
        for i in 0..inp {
            let mut acc = 0f64;
            for k in 0..r {
                acc += f64::from(b.data[o * r + k]) * f64::from(a.data[k * inp + i]);
            }
            d[o * inp + i] = scale * acc;
        }
    }
    d
}

fn images_cameras() -> (Vec<f32>, Vec<f32>) {
    let g = Golden::open(CASE);
    (g.f32("images"), g.f32("cameras"))
}

fn gpu_planes(model: &Model, branch: Branch) -> Vec<f32> {
    let (img, cams) = images_cameras();
    model
        .forward(&img, &cams, branch, None, &mut |_| true)
        .unwrap()
        .download()
        .unwrap()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Planes of the CPU reference: golden base weights (not the converted file) + the adapter file.
fn cpu_planes(adapter: Option<&Path>, branch: Branch) -> Vec<f32> {
    let (img, cams) = images_cameras();
    let a = adapter.map(|p| Weights::open_with_config(p, tiny_config()).unwrap());
    let m = CpuModel::with_adapter(&tiny_weights(), a.as_ref()).unwrap();
    m.forward_branch(&img, &cams, branch)
        .unwrap()
        .take("planes")
        .unwrap()
        .data
}

#[test]
fn adapter_factors_differ_clearly_from_the_main_lora() {
    let fx = fixture();
    let cfg = tiny_config();
    let base = tiny_weights();
    let by_name: HashMap<&str, &T> = fx.adapter.iter().map(|t| (t.name.as_str(), t)).collect();
    let f = |name: &str| T {
        name: name.into(),
        shape: base.shape(name).unwrap().to_vec(),
        data: base.f32(name).unwrap().into_owned(),
    };
    let mut smallest = f64::INFINITY;
    for t in cfg.lora_targets() {
        let w = base.f32(&t.base).unwrap();
        let dm = delta(&f(&t.a), &f(&t.b), cfg.lora_scale);
        let da = delta(by_name[t.a.as_str()], by_name[t.b.as_str()], cfg.lora_scale);
        assert_eq!(dm.len(), da.len(), "{}: update size", t.base);
        assert_eq!(w.len(), dm.len(), "{}: weight size", t.base);
        let num: f64 = dm.iter().zip(&da).map(|(x, y)| (x - y).powi(2)).sum();
        let den: f64 = w
            .iter()
            .zip(&dm)
            .map(|(&w, d)| (f64::from(w) + d).powi(2))
            .sum();
        let rel = (num / den).sqrt();
        println!("{:48} merged weight moves by {rel:.3} (relative)", t.base);
        smallest = smallest.min(rel);
    }
    assert!(
        smallest > 0.05,
        "adapter too close to the main LoRA: {smallest}"
    );
}

/// Independent of the shared merge code's plumbing: the adapter branch must equal the main branch of a
/// full weights file whose own LoRA factors ARE the adapter's (base weights unchanged).
#[test]
fn cpu_adapter_branch_equals_a_model_whose_own_lora_is_the_adapter() {
    let fx = fixture();
    let (mut all, _) = read_st(Path::new(&golden_path("slrm_tiny/weights.safetensors")));
    let by_name: HashMap<&str, &T> = fx.adapter.iter().map(|t| (t.name.as_str(), t)).collect();
    let mut swapped = 0;
    for t in &mut all {
        if let Some(a) = by_name.get(t.name.as_str()) {
            t.data.clone_from(&a.data);
            swapped += 1;
        }
    }
    assert_eq!(swapped, fx.adapter.len());
    let path = fx.dir.join("tiny-with-face-lora.safetensors");
    write_st(&path, &all, None);
    let (img, cams) = images_cameras();
    let own = CpuModel::new(&Weights::open_with_config(&path, tiny_config()).unwrap())
        .unwrap()
        .forward(&img, &cams)
        .unwrap()
        .take("planes")
        .unwrap()
        .data;
    let face = cpu_planes(Some(&fx.plain), Branch::Adapter);
    assert_eq!(bits(&face), bits(&own), "adapter branch != W + B'A'/r");
    // ... and the main branch of base + adapter is the plain model's.
    assert_eq!(
        bits(&cpu_planes(Some(&fx.plain), Branch::Main)),
        bits(&cpu_planes(None, Branch::Main))
    );
}

#[test]
fn gpu_face_adapter_from_its_own_file_matches_cpu_reference() {
    let fx = fixture();
    let g = Golden::open(CASE);
    let cpu_face = cpu_planes(Some(&fx.plain), Branch::Adapter);
    let cpu_body = cpu_planes(None, Branch::Main);
    let cpu_diff = rel_err("cpu face vs body", &cpu_face, &cpu_body);
    println!("cpu: face vs body planes rel L2 {cpu_diff:.3e}");
    assert!(cpu_diff > MIN_BRANCH_DIFF);
    with_gpu(|gpu| {
        let t0 = std::time::Instant::now();
        let base = load_model(gpu, &fx.main, None).unwrap();
        assert!(!base.has_adapter());
        let base_body = gpu_planes(&base, Branch::Main);
        let e = rel_err("gpu body vs golden", &base_body, &g.f32("planes"));
        println!("gpu body (no adapter) vs golden planes: rel L2 {e:.3e}");
        assert!(e <= REL_TOL);
        drop(base);

        let mut faces = Vec::new();
        for (label, path) in [
            ("no metadata", &fx.plain),
            ("stdgen_config metadata", &fx.with_meta),
        ] {
            let m = load_model(gpu, &fx.main, Some(path)).unwrap();
            assert!(m.has_adapter(), "{label}");
            let face = gpu_planes(&m, Branch::Adapter);
            let body = gpu_planes(&m, Branch::Main);
            let e = rel_err(label, &face, &cpu_face);
            println!("adapter ({label}): gpu face vs cpu face planes rel L2 {e:.3e}");
            assert!(e <= REL_TOL, "{label}: {e:.3e} over {REL_TOL}");
            let d = rel_err(label, &face, &body);
            println!("adapter ({label}): gpu face vs gpu body planes rel L2 {d:.3e}");
            assert!(
                d > MIN_BRANCH_DIFF,
                "{label}: the adapter barely changes the planes ({d:.3e})"
            );
            // The main branch is untouched by loading an adapter: bit-identical to the adapter-less model.
            assert_eq!(
                bits(&body),
                bits(&base_body),
                "{label}: main branch changed"
            );
            faces.push(face);
        }
        // With or without metadata: the same adapter, bit for bit.
        assert_eq!(bits(&faces[0]), bits(&faces[1]));
        println!("gpu part: {:.2} s", t0.elapsed().as_secs_f64());
    });
}

/// A damaged copy of the adapter, written under `name` (no metadata).
fn damaged(name: &str, f: impl FnOnce(&mut Vec<T>)) -> PathBuf {
    let fx = fixture();
    let mut t = fx.adapter.clone();
    f(&mut t);
    let p = fx.dir.join(name);
    write_st(&p, &t, None);
    p
}

/// The error of loading `main` + `adapter` through the public API (a model is a failure).
fn load_error(gpu: &Gpu, main: &Path, adapter: &Path) -> Error {
    match load_model(gpu, main, Some(adapter)) {
        Ok(_) => panic!("{} was accepted as an adapter", adapter.display()),
        Err(e) => {
            println!("{}: {e}", adapter.display());
            e
        }
    }
}

#[test]
fn adapter_missing_a_lora_tensor_is_refused_by_name() {
    let name = "transformer.layers.1.self_attn.qkv_lora_B";
    let path = damaged("face-missing.safetensors", |t| {
        let n = t.len();
        t.retain(|t| t.name != name);
        assert_eq!(t.len(), n - 1);
    });
    with_gpu(|gpu| {
        let e = load_error(gpu, &fixture().main, &path);
        assert!(matches!(e, Error::WeightMismatch(_)), "{e:?}");
        assert!(e.message().contains(name), "{e}");
    });
}

#[test]
fn adapter_with_a_misshaped_lora_tensor_is_refused_by_name_and_shape() {
    // k projects the condition (48 wide), not the tokens (64): A [4, 48] stored as [4, 64].
    let name = "transformer.layers.0.cross_attn.k_lora_A";
    let path = damaged("face-misshaped.safetensors", |t| {
        let k = t.iter_mut().find(|t| t.name == name).unwrap();
        assert_eq!(k.shape, [4, 48]);
        k.shape = vec![4, 64];
        k.data = vec![0.25; 4 * 64];
    });
    with_gpu(|gpu| {
        let e = load_error(gpu, &fixture().main, &path);
        assert!(matches!(e, Error::WeightMismatch(_)), "{e:?}");
        let msg = e.message();
        assert!(msg.contains("[4, 64]"), "found shape not named: {e}");
        // `load_model` checks the adapter's layout before any merge, so the error names the adapter
        // tensor and both shapes rather than the base weight it would have been merged into.
        assert!(msg.contains(name), "offending tensor not named: {e}");
        assert!(msg.contains("[4, 48]"), "expected shape not named: {e}");
    });
}

#[test]
fn adapter_of_another_rank_is_refused() {
    // Every factor consistently of rank 8 (the model, and the borrowed config, have rank 4): the products
    // compose, so only a layout check can tell; merged with the base's scale 1/4 the face branch would be
    // silently wrong (twice the intended update for a rank-8 adapter with lora_alpha = 1).
    let path = damaged("face-rank8.safetensors", |t| {
        let mut rng = Rng(8);
        for x in t.iter_mut() {
            let s = &mut x.shape;
            if x.name.ends_with("_lora_A") {
                s[0] = 8;
            } else {
                s[1] = 8;
            }
            x.data = (0..s[0] * s[1]).map(|_| rng.uniform(-0.5, 0.5)).collect();
        }
    });
    with_gpu(|gpu| {
        let e = load_error(gpu, &fixture().main, &path);
        assert!(matches!(e, Error::WeightMismatch(_)), "{e:?}");
        assert!(e.message().contains("_lora_"), "{e}");
        assert!(e.message().contains("[8, "), "{e}");
    });
}

#[test]
fn adapter_with_an_unexpected_tensor_is_refused_by_name() {
    // A base-model tensor in the adapter would be silently ignored: the face branch would not be what the
    // file says.
    let name = "transformer.norm.weight";
    let path = damaged("face-unexpected.safetensors", |t| {
        t.push(T {
            name: name.into(),
            shape: vec![64],
            data: vec![2.0; 64],
        })
    });
    with_gpu(|gpu| {
        let e = load_error(gpu, &fixture().main, &path);
        assert!(matches!(e, Error::WeightMismatch(_)), "{e:?}");
        assert!(e.message().contains(name), "{e}");
        assert!(e.message().contains("[64]"), "{e}");
    });
}

#[test]
fn adapter_on_merged_base_weights_is_refused() {
    let fx = fixture();
    let merged = Weights::open(&fx.merged).unwrap();
    assert!(merged.lora_merged());
    assert!(!merged.layout().keys().any(|k| k.contains("_lora_")));
    with_gpu(|gpu| {
        for adapter in [&fx.plain, &fx.with_meta] {
            let e = load_error(gpu, &fx.merged, adapter);
            assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
            assert!(e.message().contains("merged"), "{e}");
        }
        // The merged file alone still loads (the refusal is about the combination).
        assert!(!load_model(gpu, &fx.merged, None).unwrap().has_adapter());
    });
    // The CLI: exit code 2 (invalid argument), the reason on stderr, no output file.
    let out = fx.dir.join("trace-merged-face.safetensors");
    let r = stdgen(&[
        "trace".as_ref(),
        "--model".as_ref(),
        fx.merged.as_os_str(),
        "--face-model".as_ref(),
        fx.plain.as_os_str(),
        "--branch".as_ref(),
        "face".as_ref(),
        "--input".as_ref(),
        golden_path(CASE).as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("merged"), "{err}");
    assert!(!out.exists());
}

/// `stdgen trace` on the golden case; returns the written `planes`.
fn cli_trace(face: Option<&Path>, branch: &str, out: &Path) -> Vec<f32> {
    let (main, case) = (&fixture().main, golden_path(CASE));
    let mut args: Vec<&std::ffi::OsStr> = vec!["trace".as_ref(), "--model".as_ref(), main.as_ref()];
    if let Some(f) = face {
        args.extend(["--face-model".as_ref(), f.as_os_str()]);
    }
    args.extend([
        "--branch".as_ref(),
        branch.as_ref(),
        "--input".as_ref(),
        case.as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
        "--grid".as_ref(),
        TRACE_GRID.as_ref(),
    ]);
    let t0 = std::time::Instant::now();
    let r = stdgen(&args);
    assert!(
        r.status.success(),
        "trace --branch {branch}: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    println!(
        "cli trace --branch {branch}: {:.2} s",
        t0.elapsed().as_secs_f64()
    );
    let bytes = std::fs::read(out).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = st.tensor("planes").expect("the trace holds `planes`");
    assert_eq!(p.dtype(), Dtype::F32);
    assert_eq!(p.shape(), Golden::open(CASE).shape("planes"));
    p.data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn cli_trace_face_branch_writes_the_adapter_planes() {
    let fx = fixture();
    let dir = &fx.dir;
    let face = cli_trace(Some(&fx.plain), "face", &dir.join("trace-face.safetensors"));
    let face_meta = cli_trace(
        Some(&fx.with_meta),
        "face",
        &dir.join("trace-face-meta.safetensors"),
    );
    let body = cli_trace(Some(&fx.plain), "body", &dir.join("trace-body.safetensors"));
    let mut api_face = Vec::new();
    with_gpu(|gpu| {
        let m = load_model(gpu, &fx.main, Some(&fx.plain)).unwrap();
        api_face = gpu_planes(&m, Branch::Adapter);
    });
    for (label, planes) in [
        ("no metadata", &face),
        ("stdgen_config metadata", &face_meta),
    ] {
        let e = rel_err(label, planes, &api_face);
        println!("cli face ({label}) vs api gpu face planes: rel L2 {e:.3e}");
        assert!(e <= REL_TOL, "{label}: {e:.3e}");
    }
    let d = rel_err("cli face vs body", &face, &body);
    println!("cli face vs cli body planes: rel L2 {d:.3e}");
    assert!(d > MIN_BRANCH_DIFF, "{d:.3e}");
    let e = rel_err(
        "cli body vs golden",
        &body,
        &Golden::open(CASE).f32("planes"),
    );
    println!("cli body vs golden planes: rel L2 {e:.3e}");
    assert!(e <= REL_TOL);
    // `--branch face` without an adapter is refused by name.
    let out = dir.join("trace-face-none.safetensors");
    let r = stdgen(&[
        "trace".as_ref(),
        "--model".as_ref(),
        fx.main.as_os_str(),
        "--branch".as_ref(),
        "face".as_ref(),
        "--input".as_ref(),
        golden_path(CASE).as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("--face-model"), "{err}");
    assert!(!out.exists());
}
