//! The face layers in the generated character, on the analytic reference character (small grid, 512²
//! textures): the body layer's face chart crop is decomposed; both eyes are found; the visible iris
//! (iris layer inside the eye mask) against the truth rendered in the chart's UV space (`face_part` at
//! every texel's surface point); the iris centres against the painted ones; base_skin has no iris colour
//! where the iris is; the largest gaze offsets keep every visible iris texel inside the eye mask; the 3D
//! eye centres sit on the painted eyes; without painted eyes the result says why; the GLB's body mesh
//! has the iris primitive (alpha mask, clamp-to-edge, `KHR_texture_transform` offset 0, declared) and the
//! brow/lash overlay (blended), lifted off the body, read back with the gltf crate and validated.

// Test loops index several arrays by pixel.
#![allow(clippy::needless_range_loop)]

mod support;

use stdgen::face::FaceOutcome;
use stdgen::field::reference::FacePart;
use stdgen::field::{Layer, ReferenceCharacter};
use stdgen::mesh::model_to_output;
use stdgen::pipeline::bake::{output_to_model, TextureOptions};
use stdgen::pipeline::{self, GenerateOptions, TriangleBudget};
use support::gpu::with_gpu;

const SIZE: u32 = 512;
/// Visible-iris IoU bound (see the report of the measured value in the test output).
const MIN_IOU: f32 = 0.9;
/// Iris centre bound, in texels of the body texture.
const MAX_CENTRE_TEXELS: f32 = 1.0;

fn options() -> GenerateOptions {
    let t = TextureOptions {
        size: SIZE,
        gutter: 8,
    };
    GenerateOptions {
        grid: [64, 64, 96],
        layers: vec![Layer::Body],
        triangles: TriangleBudget {
            per_level: [8000; 5],
        },
        textures: Some(t),
        ..Default::default()
    }
}

/// The reference body's surface point seen from the front at output-frame `(x, y)` (sphere tracing along
/// -z), `None` on a miss.
fn front_hit(rc: &ReferenceCharacter, x: f32, y: f32) -> Option<[f32; 3]> {
    let mut z = 0.5f32;
    for _ in 0..200 {
        let d = rc.layer_sdf(Layer::Body, output_to_model([x, y, z]));
        if d < 1e-5 {
            return Some([x, y, z - 2e-5]);
        }
        z -= d;
        if z < -0.5 {
            return None;
        }
    }
    None
}

#[test]
fn face_pipeline_layers_of_the_reference_character() {
    with_gpu(|gpu| {
        let rc = ReferenceCharacter::new();
        let t0 = std::time::Instant::now();
        let c = pipeline::generate(gpu, &rc, &options(), &mut |_, _| true).unwrap();
        eprintln!(
            "generate + bake + face: {:.1} s",
            t0.elapsed().as_secs_f64()
        );
        let body = &c.layers[0];
        let chart = body.face_chart.as_ref().expect("face chart");
        let f = c.face.as_ref().expect("a face result");
        eprintln!("{}", f.describe());
        let l = match &f.outcome {
            FaceOutcome::Layers(l) => l,
            FaceOutcome::Unavailable(r, m) => panic!("no face layers: {r:?}: {m}"),
        };
        assert_eq!(l.gaze.eyes.len(), 2);
        let [x0, y0, w, h] = f.crop;
        assert_eq!((l.width, l.height), (w, h));
        let s = SIZE as f32;
        // Truth in the chart's UV space: face_part at each texel's front surface point.
        let (mut inter, mut uni) = (0u32, 0u32);
        let mut truth = vec![false; (w * h) as usize];
        // Iris proper (no pupil, no highlight: a highlight is as white as the eye white).
        let mut iris_only = vec![false; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let q = (y * w + x) as usize;
                let uv = [(x0 + x) as f32 / s + 0.5 / s, (y0 + y) as f32 / s + 0.5 / s];
                let xy = chart.xy(uv);
                let part = front_hit(&rc, xy[0], xy[1])
                    .filter(|_| f.covered[q])
                    .map(|p| rc.face_part(output_to_model(p)));
                truth[q] = matches!(
                    part,
                    Some(FacePart::Iris | FacePart::Pupil | FacePart::Highlight)
                );
                iris_only[q] = part == Some(FacePart::Iris);
                let got = l.iris[4 * q + 3] != 0 && l.eye_mask[q] != 0;
                inter += (truth[q] && got) as u32;
                uni += (truth[q] || got) as u32;
            }
        }
        let iou = inter as f32 / uni.max(1) as f32;
        eprintln!("visible iris IoU against face_part in UV space: {iou:.3} ({inter}/{uni})");
        assert!(inter > 20, "{inter} iris texels");
        assert!(iou >= MIN_IOU, "visible iris IoU {iou} < {MIN_IOU}");
        // Iris centres (the fitted ellipse) against the painted ones, in texels.
        let p = rc.params;
        for e in &l.gaze.eyes {
            let sign = if e.image_right { 1.0 } else { -1.0 };
            let m = [
                0.1,
                sign * (p.eye_c[0] + p.iris_c[0]),
                p.eye_c[1] + p.iris_c[1],
            ];
            let want = chart.uv(model_to_output(m));
            let d = ((e.iris_centre_uv[0] - want[0]).powi(2)
                + (e.iris_centre_uv[1] - want[1]).powi(2))
            .sqrt()
                * s;
            eprintln!(
                "eye (image right {}): iris centre {:.2} texels from the painted one",
                e.image_right, d
            );
            assert!(d <= MAX_CENTRE_TEXELS, "iris centre {d} texels off");
            // The 3D eye centre lies on the painted eye (output frame: x = model y, y = model z).
            let ec = e.eye_centre_model.expect("3D eye centre");
            assert!(
                (ec[1] - sign * p.eye_c[0]).abs() < 0.006 && (ec[2] - p.eye_c[1]).abs() < 0.008,
                "eye centre {ec:?}"
            );
        }
        assert_eq!(f.eye_centres.len(), 2);
        // base_skin under the iris: no iris colour (no such texel near the iris layer's median colour;
        // per texel the iris layer also holds highlights, as white as the eye white).
        let under: Vec<usize> = (0..(w * h) as usize)
            .filter(|&q| iris_only[q] && l.iris[4 * q + 3] != 0)
            .collect();
        let median = [0, 1, 2].map(|k| {
            let mut v: Vec<u8> = under.iter().map(|&q| l.iris[4 * q + k]).collect();
            v.sort_unstable();
            i32::from(v[v.len() / 2])
        });
        let near = under
            .iter()
            .filter(|&&q| {
                (0..3)
                    .map(|k| (i32::from(l.base_skin[4 * q + k]) - median[k]).abs())
                    .sum::<i32>()
                    < 60
            })
            .count();
        eprintln!(
            "base_skin under the iris: {near} of {} texels within 60 levels (L1) of the iris median {median:?}",
            under.len()
        );
        assert!(
            under.len() > 20 && near == 0,
            "{near} base_skin texels keep the iris colour"
        );
        // The primitives: chart triangles lifted along the normals, on the body's UVs.
        for (prim, lift) in [
            (
                f.iris.as_ref().expect("iris primitive"),
                pipeline::face::IRIS_LIFT,
            ),
            (
                f.brow_lash.as_ref().expect("brow/lash primitive"),
                pipeline::face::BROW_LASH_LIFT,
            ),
        ] {
            let pm = &prim.mesh;
            assert!(pm.n_triangles() > 4);
            for (i, &wv) in pm.weld.iter().enumerate() {
                let (p, n) = (
                    body.mesh.positions[wv as usize],
                    body.mesh.normals[wv as usize],
                );
                for a in 0..3 {
                    assert!((pm.positions[i][a] - (p[a] + lift * n[a])).abs() < 1e-6);
                }
                assert_eq!(pm.uvs[i], body.mesh.uvs[wv as usize]);
            }
            assert_eq!((prim.image.width, prim.image.height), (SIZE, SIZE));
        }
        // The body's base colour texture has base_skin: no iris colour left under the iris.
        let bc = &body.textures.as_ref().unwrap().base_color.rgba;
        let mut left = 0;
        for y in 0..h {
            for x in 0..w {
                let q = (y * w + x) as usize;
                if iris_only[q] {
                    let k = 4 * ((y0 + y) * SIZE + x0 + x) as usize;
                    let d: i32 = (0..3)
                        .map(|c| (i32::from(bc[k + c]) - median[c]).abs())
                        .sum();
                    left += (d < 60) as u32;
                }
            }
        }
        assert_eq!(left, 0, "{left} body texels keep the iris colour");
        // At rest the iris patch (whole triangles) shows no iris texel outside the eye opening; measured
        // only: iris texels over brow/lash texels (the iris is lifted above the overlay).
        let (mut outside, mut over_lash, mut shown) = (0, 0, 0);
        let ip = &f.iris.as_ref().unwrap().mesh;
        let mut in_patch = vec![false; (w * h) as usize];
        for t in ip.indices.chunks_exact(3) {
            let q = [0, 1, 2].map(|k| ip.uvs[t[k] as usize].map(|v| v * s));
            let a = (q[1][0] - q[0][0]) * (q[2][1] - q[0][1])
                - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]);
            for y in 0..h {
                for x in 0..w {
                    let c = [(x0 + x) as f32 + 0.5, (y0 + y) as f32 + 0.5];
                    let e = |p: [f32; 2], r: [f32; 2]| {
                        ((r[0] - p[0]) * (c[1] - p[1]) - (r[1] - p[1]) * (c[0] - p[0])) / a
                    };
                    if e(q[0], q[1]) >= 0.0 && e(q[1], q[2]) >= 0.0 && e(q[2], q[0]) >= 0.0 {
                        in_patch[(y * w + x) as usize] = true;
                    }
                }
            }
        }
        for q in 0..(w * h) as usize {
            if in_patch[q] && l.iris[4 * q + 3] >= 128 {
                shown += 1;
                outside += (l.eye_mask[q] == 0) as u32;
                over_lash += (l.brow_lash[4 * q + 3] != 0) as u32;
            }
        }
        eprintln!(
            "iris patch: {shown} iris texels shown, {outside} outside the eye mask, {over_lash} over brow/lash texels"
        );
        assert_eq!(
            outside, 0,
            "{outside} iris texels shown outside the eye opening"
        );
        check_glb(&c);

        // Without painted eyes (the crop's texels all skin-coloured) the result says why, with nothing
        // made up.
        let mut flat = body.textures.clone().unwrap();
        let skin = {
            let k = 4 * ((y0 + h / 2) * SIZE + x0 + w / 2) as usize;
            [
                flat.base_color.rgba[k],
                flat.base_color.rgba[k + 1],
                flat.base_color.rgba[k + 2],
            ]
        };
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                let k = 4 * (y * SIZE + x) as usize;
                flat.base_color.rgba[k..k + 3].copy_from_slice(&skin);
            }
        }
        let none = stdgen::pipeline::face::face_layers(&body.mesh, chart, &flat).unwrap();
        match &none.outcome {
            FaceOutcome::Unavailable(r, m) => {
                eprintln!("flat face: {r:?}: {m}");
                assert_eq!(*r, stdgen::face::Unavailable::NoEyes);
            }
            FaceOutcome::Layers(_) => panic!("eyes found on a flat face"),
        }
        assert!(none.eye_centres.is_empty() && none.layers().is_none());
        assert!(none.describe().contains("NoEyes"), "{}", none.describe());
        // The largest gaze offsets keep every visible iris texel of each eye inside the eye mask.
        for e in &l.gaze.eyes {
            let cx = e.eye_centre_px[0];
            let mine = |x: u32| (x as f32 > w as f32 / 2.0) == (cx > w as f32 / 2.0);
            for (yaw, pitch) in [
                (l.gaze.suggested_yaw_deg, 0.0),
                (-l.gaze.suggested_yaw_deg, 0.0),
                (0.0, l.gaze.suggested_pitch_deg),
                (0.0, -l.gaze.suggested_pitch_deg),
            ] {
                let o = e.gaze_offset(yaw, pitch);
                let (dx, dy) = ((o[0] * s).round() as i64, (o[1] * s).round() as i64);
                let mut out = 0;
                for y in 0..h {
                    for x in (0..w).filter(|&x| mine(x)) {
                        let q = (y * w + x) as usize;
                        if l.iris[4 * q + 3] == 0 || l.eye_mask[q] == 0 {
                            continue;
                        }
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        let inside = nx >= 0
                            && ny >= 0
                            && nx < w as i64
                            && ny < h as i64
                            && l.eye_mask[(ny as u32 * w + nx as u32) as usize] != 0;
                        out += (!inside) as u32;
                    }
                }
                assert_eq!(out, 0, "yaw {yaw} pitch {pitch}: offset ({dx}, {dy}) texels moves {out} iris texels out of the eye");
            }
        }
    });
}

/// The GLB: the body mesh's primitives (body, iris, brow/lash) and their materials, read back; the Khronos
/// validator (where installed) reports no error and no warning.
fn check_glb(c: &stdgen::pipeline::Character) {
    let bytes = stdgen::export::to_glb(c).unwrap();
    let (doc, _, images) = gltf::import_slice(&bytes).unwrap();
    assert!(doc.extensions_used().any(|e| e == "KHR_texture_transform"));
    let body = doc.meshes().find(|m| m.name() == Some("body")).unwrap();
    let prims: Vec<_> = body.primitives().collect();
    assert_eq!(prims.len(), 3, "body, iris, brow/lash");
    let iris = prims[1].material();
    assert_eq!(iris.name(), Some("iris"));
    assert_eq!(iris.alpha_mode(), gltf::material::AlphaMode::Mask);
    let info = iris.pbr_metallic_roughness().base_color_texture().unwrap();
    let tt = info
        .texture_transform()
        .expect("KHR_texture_transform on the iris");
    assert_eq!(tt.offset(), [0.0, 0.0]);
    let smp = info.texture().sampler();
    assert_eq!(smp.wrap_s(), gltf::texture::WrappingMode::ClampToEdge);
    assert_eq!(smp.wrap_t(), gltf::texture::WrappingMode::ClampToEdge);
    let f = c.face.as_ref().unwrap();
    let img = &images[info.texture().source().index()];
    assert_eq!(img.pixels, f.iris.as_ref().unwrap().image.rgba, "iris PNG");
    let bl = prims[2].material();
    assert_eq!(bl.name(), Some("brow_lash"));
    assert_eq!(bl.alpha_mode(), gltf::material::AlphaMode::Blend);
    assert!(bl
        .pbr_metallic_roughness()
        .base_color_texture()
        .unwrap()
        .texture_transform()
        .is_none());
    let dir = std::env::temp_dir().join(format!("stdgen-face-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("face.glb");
    std::fs::write(&out, &bytes).unwrap();
    let validator = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/gltf-validate");
    if std::path::Path::new(validator)
        .join("node_modules/gltf-validator")
        .exists()
    {
        let v = std::process::Command::new("node")
            .arg(format!("{validator}/validate.mjs"))
            .arg(&out)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&v.stdout);
        eprintln!("{text}");
        assert!(
            v.status.success() && text.contains("0 errors, 0 warnings"),
            "{text}"
        );
    } else {
        eprintln!("glTF validator not installed: skipped");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `stdgen generate --texture-size 512` writes the face primitives and prints the face outcome: the eyes
/// with their gaze travel; without the body layer, or with --no-face, there is no face and no face line.
#[test]
fn face_pipeline_cli_prints_the_face_outcome() {
    let dir = std::env::temp_dir().join(format!("stdgen-face-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("face.glb");
    let run = |layers: &str| {
        let mut words = layers.split(' ');
        let layers = words.next().unwrap();
        let r = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
            .args([
                "generate",
                "--grid",
                "64x64x96",
                "--triangles",
                "8000",
                "--texture-size",
                "512",
                "--layers",
                layers,
                "--out",
            ])
            .arg(&out)
            .args(words)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr).to_string();
        assert!(r.status.success(), "{err}");
        err
    };
    let err = run("body");
    let line = err
        .lines()
        .find(|l| l.starts_with("face: "))
        .unwrap_or_else(|| panic!("no face line:\n{err}"));
    assert!(
        line.contains("2 eyes found") && line.contains("iris travel"),
        "{line}"
    );
    let (doc, _, _) = gltf::import(&out).unwrap();
    let body = doc.meshes().find(|m| m.name() == Some("body")).unwrap();
    let names: Vec<_> = body
        .primitives()
        .map(|p| p.material().name().unwrap_or("").to_string())
        .collect();
    assert_eq!(names, ["body", "iris", "brow_lash"]);
    let err = run("cloth");
    assert!(!err.contains("face: "), "{err}");
    // --no-face: the body alone, no face line.
    let err = run("body --no-face");
    assert!(!err.contains("face: "), "{err}");
    let (doc, _, _) = gltf::import(&out).unwrap();
    let body = doc.meshes().find(|m| m.name() == Some("body")).unwrap();
    assert_eq!(body.primitives().count(), 1);
    std::fs::remove_dir_all(&dir).ok();
}
