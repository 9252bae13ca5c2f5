//! A newcomer's path through the public Rust API: convert the reference checkpoint, load it, run the model
//! on the golden case's float pixels and get the original's meshes (output frame = the reference's
//! `vertices[:, [1,2,0]]`). Also the CLI path from PNG views.

mod support;

use std::path::PathBuf;
use stdgen::field::Layer;
use stdgen::nn::config::ModelConfig;
use stdgen::nn::convert::{convert, ConvertOptions};
use stdgen::pipeline::{generate_from_views, load_model, GenerateOptions};
use support::gpu::with_gpu;
use support::meshcmp::{
    assert_matches, check_vertex_colours, compare_meshes, golden_mesh, triangles, Comparison,
};
use support::{forward_names, golden_path, rel_err, tiny_config, Golden};

/// Relative L2 error allowed per traced tensor, as in the golden tests. Measured here: worst 8.4e-7
/// (`points_semantic`, broadcast kernels), 9.0e-7 (tiled).
const REL_TOL: f64 = 2e-6;
/// Largest |colour - golden| of the end-to-end meshes, as in `slrm_gpu_golden.rs` (measured 3.3e-6 with the
/// broadcast kernels, 8.0e-6 with the tiled ones).
const E2E_COLOUR_TOL: f32 = 2e-5;
/// The same for meshes from the golden planes (measured 9.8e-7 here, 1.4e-6 in `slrm_gpu_golden.rs`).
const GOLDEN_PLANES_COLOUR_TOL: f32 = 5e-6;

/// Checks a mesh's colours against the golden `prefix_vertex_rgb` / `_vertex_colors_u8` through the
/// vertex match `c`.
fn check_colours(
    name: &str,
    g: &Golden,
    prefix: &str,
    c: &Comparison,
    colors: &[[f32; 4]],
    tol: f32,
) {
    assert_eq!(
        colors.len(),
        c.n_vertices.0,
        "{name}: one colour per vertex"
    );
    assert!(colors.iter().all(|c| c[3] == 1.0), "{name}: alpha");
    let rgb: Vec<[f32; 3]> = colors.iter().map(|c| [c[0], c[1], c[2]]).collect();
    let bytes: Vec<[u8; 3]> = g
        .u8(&format!("{prefix}_vertex_colors_u8"))
        .chunks_exact(3)
        .map(|b| [b[0], b[1], b[2]])
        .collect();
    check_vertex_colours(
        &format!("{name} colours"),
        &rgb,
        &c.golden_rows(&g.rows::<3>(&format!("{prefix}_vertex_rgb"))),
        &c.golden_rows(&bytes).concat(),
        tol,
    );
}

fn converted(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("stdgen-e2e-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("tiny.safetensors");
    let cfg = ModelConfig::from_config_file(golden_path("slrm_tiny/config.json").as_ref()).unwrap();
    convert(
        golden_path("slrm_tiny/weights.pth").as_ref(),
        &out,
        &ConvertOptions {
            config: Some(cfg),
            ..Default::default()
        },
    )
    .unwrap();
    out
}

#[test]
fn converted_checkpoint_reproduces_the_golden_meshes() {
    with_gpu(|gpu| {
        let g = Golden::open("slrm_tiny/case.safetensors");
        let model = load_model(gpu, &converted("api"), None).unwrap();
        let images = g.f32("images");
        let opts = GenerateOptions {
            grid: [8, 8, 12],
            layers: Layer::ALL.to_vec(),
            coarse_to_fine: false,
            // The reference keeps every component and every dual vertex: no clean-up.
            min_island_voxels: 0.0,
            ..Default::default()
        };
        let c = generate_from_views(gpu, &model, &images, &opts, &mut |_, _| true).unwrap();
        assert_eq!(c.layers.len(), Layer::ALL.len(), "one layer per level");
        for (l, want) in c.layers.iter().zip(Layer::ALL) {
            assert_eq!(l.layer, want, "layers in the requested order");
            let lv = l.layer.level();
            let prefix = format!("flexi_level{lv}");
            // The output frame is the reference's saved frame, `vertices[:, [1,2,0]]`.
            let gv = g.rows::<3>(&format!("{prefix}_mesh_vertices_yzx"));
            let (_, gf) = golden_mesh(&g, &prefix);
            let cmp = compare_meshes(&l.mesh.positions, &triangles(&l.mesh.indices), &gv, &gf);
            assert_matches(&format!("level {lv}"), &cmp);
            let trig = g.i32(&format!("{prefix}_empty_fix_triggered"))[0] != 0;
            assert_eq!(l.empty, trig, "level {lv}: empty flag");
            check_colours(
                &format!("level {lv}"),
                &g,
                &prefix,
                &cmp,
                &l.mesh.colors,
                E2E_COLOUR_TOL,
            );
        }
    });
}

#[test]
fn cli_generates_from_png_views_and_refuses_bad_view_sets() {
    let weights = converted("cli");
    let dir = weights.parent().unwrap().join("views");
    std::fs::create_dir_all(&dir).unwrap();
    let g = Golden::open("slrm_tiny/case.safetensors");
    let images = g.f32("images");
    let s = 64usize;
    for v in 0..6 {
        let mut img = image::RgbImage::new(s as u32, s as u32);
        for y in 0..s {
            for x in 0..s {
                let px = |c: usize| (images[((v * 3 + c) * s + y) * s + x] * 255.0).round() as u8;
                img.put_pixel(x as u32, y as u32, image::Rgb([px(0), px(1), px(2)]));
            }
        }
        img.save(dir.join(format!("{v}.png"))).unwrap();
    }
    let out = dir.join("character.glb");
    let bin = env!("CARGO_BIN_EXE_stdgen");
    let r = std::process::Command::new(bin)
        .args([
            "generate",
            "--grid",
            "16x16x24",
            "--layers",
            "body,cloth,hair,whole",
            // Vertex colours: the bake queries the network's decoder ~11 times per texel, and on lavapipe
            // the decoder costs ~0.1 ms per point (a 256x256 bake of these four layers: 339 s).
            "--no-textures",
            "--model",
        ])
        .arg(&weights)
        .arg("--views")
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("network"),
        "per-stage times include the network:\n{err}"
    );
    assert_eq!(&std::fs::read(&out).unwrap()[..4], b"glTF");

    // Five views: a named error and no file.
    std::fs::remove_file(dir.join("5.png")).unwrap();
    let out2 = dir.join("refused.glb");
    let r = std::process::Command::new(bin)
        .args(["generate", "--grid", "16x16x24", "--model"])
        .arg(&weights)
        .arg("--views")
        .arg(&dir)
        .arg("--out")
        .arg(&out2)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("no image for view 5"), "{err}");
    assert!(!out2.exists());
}

#[test]
fn trace_writes_the_reference_names_and_matches_the_golden_run() {
    let weights = converted("trace");
    let out = weights.parent().unwrap().join("trace.safetensors");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(["trace", "--model"])
        .arg(&weights)
        .arg("--input")
        .arg(golden_path("slrm_tiny/case.safetensors"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(&out).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let g = Golden::open("slrm_tiny/case.safetensors");
    let golden_names: std::collections::HashSet<String> = safetensors::SafeTensors::deserialize(
        &std::fs::read(golden_path("slrm_tiny/case.safetensors")).unwrap(),
    )
    .unwrap()
    .names()
    .into_iter()
    .map(String::from)
    .collect();
    let f32s = |name: &str| -> Vec<f32> {
        let t = st
            .tensor(name)
            .unwrap_or_else(|_| panic!("trace lacks {name}"));
        assert_eq!(t.dtype(), safetensors::Dtype::F32, "{name}: dtype");
        t.data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    // Every float tensor the trace shares with the golden run, compared; and the trace must share at least
    // the forward intermediates and the decoder outputs at the golden points and grid.
    let mut required = forward_names(&tiny_config());
    required.extend(
        [
            "points_sdf",
            "points_semantic",
            "points_rgb",
            "points_deformation",
            "grid_sdf_raw",
            "grid_semantics",
            "grid_deformation",
            "grid_weight",
            "grid_verts",
        ]
        .map(String::from),
    );
    let mut names: Vec<String> = st.names().into_iter().map(String::from).collect();
    names.sort();
    for name in &required {
        assert!(names.contains(name), "the trace lacks {name}");
    }
    let (mut compared, mut worst) = (0, (String::new(), 0f64));
    for name in &names {
        let t = st.tensor(name).unwrap();
        if t.dtype() != safetensors::Dtype::F32 || name.ends_with("_mesh_vertices") {
            continue;
        }
        if !golden_names.contains(name) {
            println!("{name}: not in the golden run");
            continue;
        }
        assert_eq!(t.shape(), g.shape(name), "{name}: shape");
        let e = rel_err(name, &f32s(name), &g.f32(name));
        println!("{name:32} rel err {e:.3e}");
        assert!(
            e <= REL_TOL,
            "{name}: relative error {e:.3e} over {REL_TOL}"
        );
        if e > worst.1 {
            worst = (name.clone(), e);
        }
        compared += 1;
    }
    println!(
        "{compared} tensors compared, worst {} {:.3e}",
        worst.0, worst.1
    );
    assert!(compared >= required.len());
    // The meshes: positions and faces as the other golden mesh tests compare them, and the empty flags.
    for l in 0..5 {
        let prefix = format!("flexi_level{l}");
        let v: Vec<[f32; 3]> = f32s(&format!("{prefix}_mesh_vertices"))
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let faces = st.tensor(&format!("{prefix}_mesh_faces")).unwrap();
        assert_eq!(faces.dtype(), safetensors::Dtype::I64);
        assert_eq!(
            faces.shape(),
            [faces.shape()[0], 3],
            "{prefix}: faces shape"
        );
        let faces: Vec<[u32; 3]> = faces
            .data()
            .chunks_exact(24)
            .map(|c| {
                std::array::from_fn(|k| {
                    let i = i64::from_le_bytes(c[8 * k..8 * k + 8].try_into().unwrap());
                    u32::try_from(i).unwrap_or_else(|_| panic!("{prefix}: face index {i}"))
                })
            })
            .collect();
        let (gv, gf) = golden_mesh(&g, &prefix);
        assert_matches(
            &format!("trace level {l}"),
            &compare_meshes(&v, &faces, &gv, &gf),
        );
        let name = format!("{prefix}_empty_fix_triggered");
        let t = st.tensor(&name).unwrap();
        assert_eq!(t.dtype(), safetensors::Dtype::I32, "{name}");
        assert_eq!(t.data(), g.i32(&name)[0].to_le_bytes(), "{name}");
    }
}

/// The CPU reference field (planes from the CPU graph) extracted on the GPU: its device path uploads planes
/// and decoder, and the meshes equal the original's.
#[test]
fn cpu_reference_field_extracts_on_the_gpu() {
    use stdgen::extract::{extract, ExtractOptions};
    use stdgen::field::GridSpec;
    use stdgen::nn::reference::CpuModel;
    use stdgen::nn::weights::Weights;
    with_gpu(|gpu| {
        let g = Golden::open("slrm_tiny/case.safetensors");
        let cfg =
            ModelConfig::from_config_file(golden_path("slrm_tiny/config.json").as_ref()).unwrap();
        let w =
            Weights::open_with_config(golden_path("slrm_tiny/weights.safetensors").as_ref(), cfg)
                .unwrap();
        let model = CpuModel::new(&w).unwrap();
        let field = model.field(g.f32("planes")).unwrap();
        let mut opts = ExtractOptions::new(GridSpec::stdgen([8, 8, 12]));
        opts.layers = vec![Layer::Whole, Layer::Cloth];
        opts.coarse_to_fine = false;
        let ex = extract(gpu, &field, &opts, &mut |_, _| true).unwrap();
        assert_eq!(ex.layers.len(), 2, "the two requested layers");
        for (l, want) in ex.layers.iter().zip([Layer::Whole, Layer::Cloth]) {
            assert_eq!(l.layer, want, "layers in the requested order");
            let lv = l.layer.level();
            let prefix = format!("flexi_level{lv}");
            let (gv, gf) = golden_mesh(&g, &prefix);
            let cmp = compare_meshes(&l.mesh.positions, &triangles(&l.mesh.indices), &gv, &gf);
            assert_matches(&format!("cpu field level {lv}"), &cmp);
            check_colours(
                &format!("cpu field level {lv}"),
                &g,
                &prefix,
                &cmp,
                &l.mesh.colors,
                GOLDEN_PLANES_COLOUR_TOL,
            );
        }
    });
}
