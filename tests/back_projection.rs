//! Input-view back-projection with known truth: the six input views of the analytic reference character
//! rendered on the GPU (`view_render`, 320 px), a degraded field whose colour is blurry (the character
//! replayed from its 64 x 64 x 96 extraction lattice, nearest vertex, colours box-averaged over each
//! vertex's 5 x 5 x 5 neighbourhood; the replayed SDF extracts the same surface), and the texture error
//! against the character's exact colour at 10^4 random surface points per layer (the method of
//! tests/texture_bake.rs), baked without and with the views through `pipeline::generate_with_views`.

// Test loops index several arrays by vertex and channel.
#![allow(clippy::needless_range_loop)]

mod support;

use stdgen::field::render::{self, PinholeCamera, TraceOptions, INPUT_REACH};
use stdgen::field::{linear_to_srgb8, srgb8_to_linear, Field, FieldSample, GridField, GridSpec};
use stdgen::field::{Layer, ReferenceCharacter};
use stdgen::mesh::model_to_output;
use stdgen::nn::cameras::INPUT_CAMERAS;
use stdgen::pipeline::backproject::Views;
use stdgen::pipeline::bake::{output_to_model, TextureOptions};
use stdgen::pipeline::{self, CharacterLayer, GenerateOptions, TriangleBudget};
use support::gpu::{with_gpu, Rng};

const SIZE: u32 = 256;
const GRID: [u32; 3] = [64, 64, 96];
const VIEW: u32 = 320;
/// Half-width of the colour blur, in lattice vertices.
const BLUR: usize = 2;

fn options() -> GenerateOptions {
    let t = TextureOptions {
        size: SIZE,
        gutter: 8,
    };
    GenerateOptions {
        grid: GRID,
        layers: vec![Layer::Body, Layer::Cloth, Layer::Hair],
        triangles: TriangleBudget {
            per_level: [8000; 5],
        },
        atlas: Some(t.atlas()),
        textures: Some(t),
        // The face step rewrites the body texture's eyes; it is not what this test measures.
        face: false,
        ..Default::default()
    }
}

/// The degraded field: the reference character sampled at every vertex of the extraction lattice, its
/// colour sRGB-encoded (the replay's colour space) and box-averaged over the (2r + 1)^3 neighbourhood.
fn blurry_field(rc: &ReferenceCharacter, r: usize) -> GridField {
    let spec = GridSpec::stdgen(GRID);
    let d = spec.vertex_dims().map(|x| x as usize);
    let n = d[0] * d[1] * d[2];
    let pts: Vec<[f32; 3]> = (0..n as u64)
        .map(|v| spec.vertex_position(spec.vertex_coord(v)))
        .collect();
    let mut s = vec![FieldSample::default(); n];
    rc.eval_points_cpu(&pts, &mut s);
    let srgb: Vec<[f32; 3]> = s
        .iter()
        .map(|x| x.rgb.map(|c| f32::from(linear_to_srgb8(c)) / 255.0))
        .collect();
    let idx = |x: usize, y: usize, z: usize| (x * d[1] + y) * d[2] + z;
    let mut out = s.clone();
    for x in 0..d[0] {
        for y in 0..d[1] {
            for z in 0..d[2] {
                let mut acc = [0f32; 3];
                let mut k = 0.0;
                for xx in x.saturating_sub(r)..(x + r + 1).min(d[0]) {
                    for yy in y.saturating_sub(r)..(y + r + 1).min(d[1]) {
                        for zz in z.saturating_sub(r)..(z + r + 1).min(d[2]) {
                            let c = srgb[idx(xx, yy, zz)];
                            for a in 0..3 {
                                acc[a] += c[a];
                            }
                            k += 1.0;
                        }
                    }
                }
                out[idx(x, y, z)].rgb = acc.map(|a| a / k);
            }
        }
    }
    GridField::new(spec, out, Vec::new()).unwrap()
}

/// Bilinear sample (texel centres at (i + 0.5) / W, clamp to edge) of an RGBA8 image at `uv`.
fn bilinear(rgba: &[u8], size: u32, uv: [f32; 2]) -> [f32; 3] {
    let s = size as i64;
    let x = uv[0] * size as f32 - 0.5;
    let y = uv[1] * size as f32 - 0.5;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let mut out = [0f32; 3];
    for (dy, wy) in [(0i64, 1.0 - fy), (1, fy)] {
        for (dx, wx) in [(0i64, 1.0 - fx), (1, fx)] {
            let xi = (x0 as i64 + dx).clamp(0, s - 1);
            let yi = (y0 as i64 + dy).clamp(0, s - 1);
            let k = ((yi * s + xi) * 4) as usize;
            for c in 0..3 {
                out[c] += wx * wy * srgb8_to_linear(rgba[k + c]);
            }
        }
    }
    out
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The true layer surface point (output frame) nearest to `p` (Newton along the SDF's gradient).
fn truth(rc: &ReferenceCharacter, layer: Layer, p: [f32; 3]) -> Option<[f32; 3]> {
    let mut q = output_to_model(p);
    let h = 1e-4;
    for _ in 0..10 {
        let d = rc.layer_sdf(layer, q);
        let g = [0, 1, 2].map(|a| {
            let (mut lo, mut hi) = (q, q);
            lo[a] -= h;
            hi[a] += h;
            (rc.layer_sdf(layer, hi) - rc.layer_sdf(layer, lo)) / (2.0 * h)
        });
        let gg = dot(g, g);
        if gg < 1e-12 {
            return None;
        }
        q = [0, 1, 2].map(|a| q[a] - g[a] * d / gg);
    }
    (rc.layer_sdf(layer, q).abs() < 1e-5).then(|| model_to_output(q))
}

/// Mean colour error (RGB distance in sRGB bytes) of the layer's base colour texture against the exact
/// colour at the nearest true surface point, at 10^4 area-uniform random points of its triangles (the same
/// points for the same mesh).
fn colour_error(rc: &ReferenceCharacter, l: &CharacterLayer) -> f32 {
    let m = &l.mesh;
    let t = l.textures.as_ref().unwrap();
    let n_tri = m.indices.len() / 3;
    let mut cdf = Vec::with_capacity(n_tri);
    let mut acc = 0.0f64;
    for f in 0..n_tri {
        let v = [0, 1, 2].map(|c| m.positions[m.indices[f * 3 + c] as usize]);
        let e1 = [0, 1, 2].map(|k| v[1][k] - v[0][k]);
        let e2 = [0, 1, 2].map(|k| v[2][k] - v[0][k]);
        let c = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        acc += f64::from(dot(c, c).sqrt());
        cdf.push(acc);
    }
    let mut rng = Rng(42 + l.layer.level() as u64);
    let mut err = Vec::new();
    let mut tries = 0;
    while err.len() < 10_000 && tries < 40_000 {
        tries += 1;
        let r = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * acc;
        let f = cdf.partition_point(|&c| c < r).min(n_tri - 1);
        let (mut a, mut b) = (rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0));
        if a + b > 1.0 {
            (a, b) = (1.0 - a, 1.0 - b);
        }
        let w = [1.0 - a - b, a, b];
        let v = [0, 1, 2].map(|c| m.indices[f * 3 + c] as usize);
        let p = [0, 1, 2].map(|k| (0..3).map(|c| w[c] * m.positions[v[c]][k]).sum::<f32>());
        let uv = [0, 1].map(|k| (0..3).map(|c| w[c] * m.uvs[v[c]][k]).sum::<f32>());
        let Some(q) = truth(rc, l.layer, p) else {
            continue;
        };
        let want = rc.eval_sample(output_to_model(q)).rgb.map(linear_to_srgb8);
        let got = bilinear(&t.base_color.rgba, SIZE, uv).map(linear_to_srgb8);
        err.push(
            (0..3)
                .map(|k| (f32::from(got[k]) - f32::from(want[k])).powi(2))
                .sum::<f32>()
                .sqrt(),
        );
    }
    assert_eq!(
        err.len(),
        10_000,
        "{}: too few points reached the true surface",
        l.layer.name()
    );
    err.iter().sum::<f32>() / err.len() as f32
}

/// Texture colour error (mean RGB distance in sRGB bytes over 10^4 random surface points per layer) of
/// the blurry field's bake without and with back-projection of the six rendered input views: with the
/// views it is lower on every layer and the sum over the layers at least 5% lower; the two bakes share the
/// meshes; without views no texel is taken from them, with views each layer takes at least 10% of its
/// covered texels' count from them, and adding the holistic layer (whose mesh lies on the parts' in every
/// depth buffer) leaves each part layer at least 90% of its texels from the views.
/// Measured on lavapipe (grid 64 x 64 x 96, 8000 triangles per layer, 256² textures, 320 px views, blur
/// 5 x 5 x 5): body 14.46 -> 13.73, cloth 53.22 -> 49.74, hair 11.77 -> 8.33 (18114 / 3590 / 33318 texels
/// from the views). The body gains little: most of its error sits under the cloth, which no view sees,
/// and where the 64-grid cloth mesh misses the cloth in front of the body (the views show it) the colour
/// agreement threshold has to reject the views. The cloth's large error is its atlas at 256² (90 covered
/// texels), the same with and without views.
#[test]
fn back_projection_lowers_texture_error_on_the_reference_character() {
    let rc = ReferenceCharacter::default();
    let field = blurry_field(&rc, BLUR);
    with_gpu(|gpu| {
        let opts = TraceOptions::default();
        let t0 = std::time::Instant::now();
        let renders: Vec<_> = INPUT_CAMERAS
            .iter()
            .map(|row| {
                let cam = PinholeCamera::from_input_camera(row, VIEW, VIEW, INPUT_REACH).unwrap();
                render::render_reference_gpu(gpu, &cam, &opts).unwrap()
            })
            .collect();
        let render_s = t0.elapsed().as_secs_f64();
        let views = Views::from_renders(&renders).unwrap();
        let t0 = std::time::Instant::now();
        let plain = pipeline::generate(gpu, &field, &options(), &mut |_, _| true).unwrap();
        let plain_s = t0.elapsed().as_secs_f64();
        let t0 = std::time::Instant::now();
        let seen =
            pipeline::generate_with_views(gpu, &field, &options(), Some(views), &mut |_, _| true)
                .unwrap();
        let seen_s = t0.elapsed().as_secs_f64();
        let (mut sum0, mut sum1) = (0.0, 0.0);
        for (a, b) in plain.layers.iter().zip(&seen.layers) {
            assert_eq!(
                a.mesh,
                b.mesh,
                "{}: the two runs made different meshes",
                a.layer.name()
            );
            let (ta, tb) = (a.textures.as_ref().unwrap(), b.textures.as_ref().unwrap());
            assert_eq!(ta.stats.from_views, 0);
            let live = tb.stats.covered + tb.stats.gutter;
            let (e0, e1) = (colour_error(&rc, a), colour_error(&rc, b));
            eprintln!(
                "{}: colour error without views {e0:.2}, with views {e1:.2}; {} of {live} texels from the views; \
                 bake {:.3} s without, {:.3} s with the views",
                a.layer.name(),
                tb.stats.from_views,
                ta.stats.time_s,
                tb.stats.time_s
            );
            assert!(
                tb.stats.from_views * 10 >= tb.stats.covered,
                "{}: only {} texels from the views",
                a.layer.name(),
                tb.stats.from_views
            );
            assert!(
                e1 < e0,
                "{}: error with views {e1} is not below {e0}",
                a.layer.name()
            );
            sum0 += e0;
            sum1 += e1;
        }
        // With the holistic layer too (its surface is the parts', so its mesh lies on theirs in every
        // depth buffer), each part layer still takes at least 90% as many texels from the views.
        let mut with_whole = options();
        with_whole.layers.push(Layer::Whole);
        let views = Views::from_renders(&renders).unwrap();
        let all =
            pipeline::generate_with_views(gpu, &field, &with_whole, Some(views), &mut |_, _| true)
                .unwrap();
        for (a, b) in seen.layers.iter().zip(&all.layers) {
            let (na, nb) = (
                a.textures.as_ref().unwrap().stats.from_views,
                b.textures.as_ref().unwrap().stats.from_views,
            );
            eprintln!(
                "{}: {na} texels from the views, {nb} with the holistic layer",
                a.layer.name()
            );
            assert!(
                nb * 10 >= na * 9,
                "{}: {nb} of {na} texels with the holistic layer",
                a.layer.name()
            );
        }
        let whole = all.layers[3].textures.as_ref().unwrap().stats;
        eprintln!(
            "whole: {} of {} texels from the views",
            whole.from_views,
            whole.covered + whole.gutter
        );
        assert!(
            whole.from_views * 10 >= whole.covered,
            "whole: {} texels from the views",
            whole.from_views
        );
        let vis = seen
            .stats
            .stages
            .iter()
            .find(|s| s.name == "visibility")
            .unwrap()
            .wall_s;
        eprintln!(
            "back-projection: mean error over the layers {:.2} -> {:.2}; renders {render_s:.2} s, generate \
             {plain_s:.2} s without and {seen_s:.2} s with the views (visibility {vis:.3} s)",
            sum0 / 3.0,
            sum1 / 3.0
        );
        assert!(
            sum1 <= 0.95 * sum0,
            "error with views {sum1} is not 5% below {sum0}"
        );
    });
}

/// The tiny golden model, converted for the CLI.
fn converted_tiny() -> std::path::PathBuf {
    use stdgen::nn::config::ModelConfig;
    use stdgen::nn::convert::{convert, ConvertOptions};
    let dir = std::env::temp_dir().join(format!("stdgen-bp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("tiny.safetensors");
    let cfg = ModelConfig::from_config_file(support::golden_path("slrm_tiny/config.json").as_ref())
        .unwrap();
    convert(
        support::golden_path("slrm_tiny/weights.pth").as_ref(),
        &out,
        &ConvertOptions {
            config: Some(cfg),
            ..Default::default()
        },
    )
    .unwrap();
    out
}

/// The texels each layer's bake took from the input views, from `generate`'s stderr.
fn texels_from_views(stderr: &str) -> Vec<usize> {
    stderr
        .lines()
        .filter_map(|l| {
            let i = l.find(" texels from the input views")?;
            l[..i].rsplit(' ').next()?.parse().ok()
        })
        .collect()
}

/// `stdgen generate --model M --views DIR --texture-size 128` back-projects the views (the tiny golden
/// model on its golden views, body layer: some of its texels come from the views, measured 582),
/// `--no-back-projection` bakes from the field alone (0 texels), and both write a GLB.
#[test]
fn back_projection_cli_flag() {
    let weights = converted_tiny();
    let dir = weights.parent().unwrap().join("views");
    std::fs::create_dir_all(&dir).unwrap();
    let g = support::Golden::open("slrm_tiny/case.safetensors");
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
    let run = |extra: &[&str]| {
        let out = dir.join("character.glb");
        let _ = std::fs::remove_file(&out);
        let r = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
            .args(["generate", "--grid", "16x16x24", "--layers", "body"])
            .args([
                "--texture-size",
                "128",
                "--triangles",
                "600",
                "--no-face",
                "--model",
            ])
            .arg(&weights)
            .arg("--views")
            .arg(&dir)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr).to_string();
        assert!(r.status.success(), "{err}");
        assert_eq!(&std::fs::read(&out).unwrap()[..4], b"glTF");
        eprintln!("{err}");
        texels_from_views(&err)
    };
    let with = run(&[]);
    let without = run(&["--no-back-projection"]);
    eprintln!("texels from the views: {with:?} with, {without:?} without back-projection");
    assert_eq!(with.len(), without.len());
    assert!(!with.is_empty(), "one bake line per layer");
    assert!(
        with.iter().sum::<usize>() > 0,
        "no texel from the views: {with:?}"
    );
    assert!(without.iter().all(|&n| n == 0), "{without:?}");
}
