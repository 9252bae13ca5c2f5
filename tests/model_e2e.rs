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
use support::meshcmp::{assert_matches, compare_meshes};
use support::{golden_path, Golden};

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
            ..Default::default()
        };
        let c = generate_from_views(gpu, &model, &images, &opts, &mut |_, _| true).unwrap();
        for l in &c.layers {
            let lv = l.layer.level();
            let gv = g.rows::<3>(&format!("flexi_level{lv}_mesh_vertices_yzx"));
            let gf: Vec<[u32; 3]> = g
                .i64(&format!("flexi_level{lv}_mesh_faces"))
                .chunks_exact(3)
                .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
                .collect();
            let faces: Vec<[u32; 3]> = l
                .mesh
                .indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]])
                .collect();
            assert_matches(
                &format!("level {lv}"),
                &compare_meshes(&l.mesh.positions, &faces, &gv, &gf),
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
    let f32s = |name: &str| -> Vec<f32> {
        let t = st
            .tensor(name)
            .unwrap_or_else(|_| panic!("trace lacks {name}"));
        t.data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    for name in [
        "enc_last_hidden_state",
        "enc_layer1_out",
        "tr_layer1_out",
        "planes",
        "points_sdf",
        "points_semantic",
        "points_rgb",
        "points_deformation",
        "grid_sdf_raw",
        "grid_semantics",
        "grid_deformation",
        "grid_weight",
        "grid_verts",
    ] {
        let (a, b) = (f32s(name), g.f32(name));
        assert_eq!(a.len(), b.len(), "{name}: length");
        let num: f64 = a
            .iter()
            .zip(&b)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum::<f64>().sqrt();
        println!("{name}: relative L2 error {:.2e}", num / den);
        assert!(num / den <= 1e-4, "{name}: relative error {}", num / den);
    }
    for l in 0..5 {
        let v = f32s(&format!("flexi_level{l}_mesh_vertices"));
        let faces = st.tensor(&format!("flexi_level{l}_mesh_faces")).unwrap();
        assert_eq!(faces.dtype(), safetensors::Dtype::I64);
        assert_eq!(
            v.len() / 3,
            g.rows::<3>(&format!("flexi_level{l}_mesh_vertices")).len(),
            "level {l} vertices"
        );
        assert_eq!(
            faces.shape()[0],
            g.i64(&format!("flexi_level{l}_mesh_faces")).len() / 3,
            "level {l} faces"
        );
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
        for l in &ex.layers {
            let lv = l.layer.level();
            let faces: Vec<[u32; 3]> = l
                .mesh
                .indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]])
                .collect();
            let (gv, gf) = support::meshcmp::golden_mesh(&g, &format!("flexi_level{lv}"));
            assert_matches(
                &format!("cpu field level {lv}"),
                &compare_meshes(&l.mesh.positions, &faces, &gv, &gf),
            );
        }
    });
}
