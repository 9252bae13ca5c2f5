//! The texture bake end to end on the analytic reference character (small grid, 512² textures): the
//! base colour texture against the field's exact colour at random surface points, the normal map against
//! the true surface normal, seams at the mip levels, the GLB (materials, embedded PNGs, TANGENT, read back
//! with the gltf crate, Khronos validator where installed), textures off = the GLB as before, and bad
//! texture sizes as named errors through the options and the CLI.

// Test loops index several arrays by vertex and channel.
#![allow(clippy::needless_range_loop)]

mod support;

use std::process::Command;
use stdgen::field::{linear_to_srgb8, srgb8_to_linear};
use stdgen::field::{Layer, ReferenceCharacter};
use stdgen::mesh::model_to_output;
use stdgen::pipeline::bake::{output_to_model, TextureOptions};
use stdgen::pipeline::{self, CharacterLayer, GenerateOptions, TriangleBudget};
use support::gpu::{with_gpu, Rng};

const SIZE: u32 = 512;

fn options(textures: bool) -> GenerateOptions {
    GenerateOptions {
        grid: [64, 64, 96],
        layers: vec![Layer::Body, Layer::Cloth, Layer::Hair],
        triangles: TriangleBudget {
            per_level: [8000; 5],
        },
        atlas: Some(
            TextureOptions {
                size: SIZE,
                gutter: 8,
            }
            .atlas(),
        ),
        textures: textures.then_some(TextureOptions {
            size: SIZE,
            gutter: 8,
        }),
        ..Default::default()
    }
}

/// Bilinear sample (texel centres at (i + 0.5) / W, clamp to edge) of an RGBA8 image at `uv`, per channel
/// through `decode`.
fn bilinear(rgba: &[u8], size: u32, uv: [f32; 2], decode: impl Fn(u8) -> f32) -> [f32; 3] {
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
                out[c] += wx * wy * decode(rgba[k + c]);
            }
        }
    }
    out
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f32; 3]) -> [f32; 3] {
    let l = dot(a, a).sqrt().max(1e-20);
    a.map(|x| x / l)
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The true layer surface point and unit normal (output frame) nearest to `p` (Newton along the SDF's
/// gradient; `None` if it does not converge).
fn truth(rc: &ReferenceCharacter, layer: Layer, p: [f32; 3]) -> Option<([f32; 3], [f32; 3])> {
    let mut q = output_to_model(p);
    let h = 1e-4;
    let grad = |q: [f32; 3]| {
        [0, 1, 2].map(|a| {
            let (mut lo, mut hi) = (q, q);
            lo[a] -= h;
            hi[a] += h;
            (rc.layer_sdf(layer, hi) - rc.layer_sdf(layer, lo)) / (2.0 * h)
        })
    };
    for _ in 0..10 {
        let d = rc.layer_sdf(layer, q);
        let g = grad(q);
        let gg = dot(g, g);
        if gg < 1e-12 {
            return None;
        }
        q = sub(q, g.map(|x| x * d / gg));
    }
    (rc.layer_sdf(layer, q).abs() < 1e-5)
        .then(|| (model_to_output(q), norm(model_to_output(grad(q)))))
}

fn percentile(v: &mut [f32], p: f64) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f64 * p) as usize]
}

struct Measured {
    mean: f32,
    p99: f32,
    vertex_mean: f32,
    normal_map_deg: f32,
    vertex_normal_deg: f32,
}

/// At 10^4 area-uniform random points of the layer's triangles: the bilinear texture colour against the
/// field's exact colour at the nearest true surface point (RGB distance in sRGB bytes; vertex colours
/// interpolated the same way for comparison), and the normal an engine reconstructs from NORMAL, TANGENT
/// and the normal map against the true surface normal (mean angle; interpolated NORMAL for comparison).
fn measure(rc: &ReferenceCharacter, l: &CharacterLayer) -> Measured {
    let m = &l.mesh;
    let t = l.textures.as_ref().unwrap();
    let n_tri = m.indices.len() / 3;
    let area: Vec<f64> = (0..n_tri)
        .map(|f| {
            let v = [0, 1, 2].map(|c| m.positions[m.indices[f * 3 + c] as usize]);
            let c = cross(sub(v[1], v[0]), sub(v[2], v[0]));
            f64::from(dot(c, c).sqrt())
        })
        .collect();
    let mut cdf = Vec::with_capacity(n_tri);
    let mut acc = 0.0;
    for a in &area {
        acc += a;
        cdf.push(acc);
    }
    let mut rng = Rng(42 + l.layer.level() as u64);
    let (mut err, mut verr, mut nmap, mut nvert) = (vec![], vec![], vec![], vec![]);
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
        let lerp3 = |x: &dyn Fn(usize) -> [f32; 3]| {
            let mut o = [0f32; 3];
            for c in 0..3 {
                for k in 0..3 {
                    o[k] += w[c] * x(v[c])[k];
                }
            }
            o
        };
        let p = lerp3(&|i| m.positions[i]);
        let uv = [0, 1].map(|k| (0..3).map(|c| w[c] * m.uvs[v[c]][k]).sum::<f32>());
        let Some((q, n_true)) = truth(rc, l.layer, p) else {
            continue;
        };
        let want = rc.eval_sample(output_to_model(q)).rgb.map(linear_to_srgb8);
        let got = bilinear(&t.base_color.rgba, SIZE, uv, srgb8_to_linear).map(linear_to_srgb8);
        let vc = lerp3(&|i| [m.colors[i][0], m.colors[i][1], m.colors[i][2]]).map(linear_to_srgb8);
        let dist = |a: [u8; 3]| {
            (0..3)
                .map(|k| (f32::from(a[k]) - f32::from(want[k])).powi(2))
                .sum::<f32>()
                .sqrt()
        };
        err.push(dist(got));
        verr.push(dist(vc));
        let nv = norm(lerp3(&|i| m.normals[i]));
        let tan = lerp3(&|i| [t.tangents[i][0], t.tangents[i][1], t.tangents[i][2]]);
        let bit = cross(nv, tan).map(|x| x * t.tangents[v[0]][3]);
        let ts = bilinear(&t.normal.rgba, SIZE, uv, |x| {
            f32::from(x) / 255.0 * 2.0 - 1.0
        });
        let nm = norm([0, 1, 2].map(|k| tan[k] * ts[0] + bit[k] * ts[1] + nv[k] * ts[2]));
        let ang = |a: [f32; 3]| dot(a, n_true).clamp(-1.0, 1.0).acos().to_degrees();
        nmap.push(ang(nm));
        nvert.push(ang(nv));
    }
    assert_eq!(
        err.len(),
        10_000,
        "{}: too few points reached the true surface",
        l.layer.name()
    );
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    Measured {
        mean: mean(&err),
        p99: percentile(&mut err, 0.99),
        vertex_mean: mean(&verr),
        normal_map_deg: mean(&nmap),
        vertex_normal_deg: mean(&nvert),
    }
}

/// Colour error (RGB distance in sRGB bytes) at 10^4 random surface points per layer: body and hair mean
/// <= 3 and 99th percentile <= 60 (the part colours are flat, the error sits on the part boundaries), cloth
/// mean <= 16 (measured 0.52, 2.31, 12.6; vertex colours 0.79, 2.49, 13.2); on every layer the normal an
/// engine reconstructs from the normal map is closer to the true normal than the interpolated vertex
/// normal (measured 5.4 / 7.7 / 19.5 degrees against 5.6 / 12.0 / 38.7).
/// Seams: at mip levels 0-2 (box filter) every 2^l block holding a chart-border texel holds only chart
/// or gutter texels, never push-pull filler, and its colour is within 60 of the border texel's for 99% of
/// them; at every level, every texel is opaque. The GLB reads back with its materials and images.
#[test]
fn texture_bake_reference_character_colour_normals_seams_and_glb() {
    with_gpu(|gpu| {
        let rc = ReferenceCharacter::default();
        let t0 = std::time::Instant::now();
        let c = pipeline::generate(gpu, &rc, &options(true), &mut |_, _| true).unwrap();
        eprintln!("generate with bake: {:.2} s", t0.elapsed().as_secs_f64());
        for l in &c.layers {
            let t = l.textures.as_ref().expect("textures per layer");
            assert_eq!(t.tangents.len(), l.mesh.positions.len());
            assert_eq!(t.base_color.rgba.len(), (SIZE * SIZE * 4) as usize);
            let m = measure(&rc, l);
            eprintln!(
                "{}: colour error mean {:.2} p99 {:.1} (vertex colours mean {:.2}); normal error: map {:.2} deg, \
                 vertex normal {:.2} deg; {:?}",
                l.layer.name(),
                m.mean,
                m.p99,
                m.vertex_mean,
                m.normal_map_deg,
                m.vertex_normal_deg,
                t.stats
            );
            eprintln!("{}: atlas {:?}", l.layer.name(), l.atlas);
            // The cloth's looser bounds: at this grid its atlas is hundreds of charts a few texels wide, so
            // bilinear taps straddle charts (its p99 is printed, not bounded).
            let mean_bound = if l.layer == Layer::Cloth { 16.0 } else { 3.0 };
            assert!(
                m.normal_map_deg < m.vertex_normal_deg,
                "{}: normal map {} deg vs vertex normals {} deg",
                l.layer.name(),
                m.normal_map_deg,
                m.vertex_normal_deg
            );
            assert!(
                m.mean <= mean_bound,
                "{}: colour error mean {}",
                l.layer.name(),
                m.mean
            );
            if l.layer != Layer::Cloth {
                assert!(
                    m.p99 <= 60.0,
                    "{}: colour error p99 {}",
                    l.layer.name(),
                    m.p99
                );
            }
            seams(l);
        }
        glb(&c);
    });
}

fn seams(l: &CharacterLayer) {
    let t = l.textures.as_ref().unwrap();
    let s = SIZE as usize;
    let cov = &t.coverage;
    let border: Vec<usize> = (0..s * s)
        .filter(|&k| {
            let (x, y) = (k % s, k / s);
            cov[k] == 1
                && [
                    (x.wrapping_sub(1), y),
                    (x + 1, y),
                    (x, y.wrapping_sub(1)),
                    (x, y + 1),
                ]
                .iter()
                .any(|&(a, b)| a < s && b < s && cov[b * s + a] != 1)
        })
        .collect();
    assert!(!border.is_empty());
    // Box-filtered mip chain.
    let mut levels = vec![t
        .base_color
        .rgba
        .iter()
        .map(|&b| f32::from(b))
        .collect::<Vec<f32>>()];
    let mut n = s;
    while n > 1 {
        let h = n / 2;
        let prev = levels.last().unwrap();
        let mut next = vec![0f32; h * h * 4];
        for y in 0..h {
            for x in 0..h {
                for c in 0..4 {
                    next[(y * h + x) * 4 + c] = [(0, 0), (1, 0), (0, 1), (1, 1)]
                        .iter()
                        .map(|&(a, b)| prev[((2 * y + b) * n + 2 * x + a) * 4 + c])
                        .sum::<f32>()
                        / 4.0;
                }
            }
        }
        levels.push(next);
        n = h;
    }
    for (l_i, lv) in levels.iter().enumerate() {
        assert!(
            lv.chunks(4).all(|p| p[3] == 255.0),
            "{}: level {l_i} not opaque",
            l.layer.name()
        );
    }
    for l_i in 0..=2usize {
        let b = 1 << l_i;
        let n = s >> l_i;
        let mut d = Vec::with_capacity(border.len());
        for &k in &border {
            let (x, y) = (k % s, k / s);
            let (bx, by) = (x / b * b, y / b * b);
            for yy in by..by + b {
                for xx in bx..bx + b {
                    assert_ne!(
                        cov[yy * s + xx],
                        0,
                        "{}: level {l_i}: filler next to border texel {k}",
                        l.layer.name()
                    );
                }
            }
            let m = &levels[l_i][((y >> l_i) * n + (x >> l_i)) * 4..][..3];
            let o = &t.base_color.rgba[k * 4..k * 4 + 3];
            d.push(
                (0..3)
                    .map(|c| (m[c] - f32::from(o[c])).powi(2))
                    .sum::<f32>()
                    .sqrt(),
            );
        }
        let p99 = percentile(&mut d, 0.99);
        eprintln!(
            "{}: mip {l_i}: {} border texels, colour change p99 {p99:.1}",
            l.layer.name(),
            border.len()
        );
        // The cloth's numbers are printed, not bounded (see the colour test).
        if l.layer != Layer::Cloth {
            assert!(
                p99 <= 60.0,
                "{}: level {l_i}: border colour change p99 {p99}",
                l.layer.name()
            );
        }
    }
}

fn glb(c: &pipeline::Character) {
    let bytes = stdgen::export::to_glb(c).unwrap();
    let (doc, buffers, images) = gltf::import_slice(&bytes).expect("the gltf importer accepts it");
    // Two per layer, and the face's iris and brow/lash layers (tests/face_pipeline.rs).
    let face = c.face.as_ref().map_or(0, |f| {
        f.iris.is_some() as usize + f.brow_lash.is_some() as usize
    });
    assert_eq!(images.len(), 2 * c.layers.len() + face);
    for img in &images {
        assert_eq!((img.width, img.height), (SIZE, SIZE));
    }
    for (mesh, l) in doc.meshes().zip(&c.layers) {
        let prim = mesh.primitives().next().unwrap();
        let r = prim.reader(|b| Some(&buffers[b.index()]));
        let tan: Vec<[f32; 4]> = r.read_tangents().expect("TANGENT").collect();
        assert_eq!(tan.len(), l.mesh.positions.len());
        assert!(
            r.read_colors(0).is_none(),
            "a textured primitive has no COLOR_0"
        );
        assert!(r.read_tex_coords(0).is_some());
        let mat = prim.material();
        assert_eq!(mat.name(), Some(l.layer.name()));
        let base = mat
            .pbr_metallic_roughness()
            .base_color_texture()
            .expect("baseColorTexture");
        let normal = mat.normal_texture().expect("normalTexture");
        let t = l.textures.as_ref().unwrap();
        let bi = &images[base.texture().source().index()];
        assert_eq!(
            bi.pixels,
            t.base_color.rgba,
            "{}: base colour PNG",
            l.layer.name()
        );
        let ni = &images[normal.texture().source().index()];
        assert_eq!(ni.pixels, t.normal.rgba, "{}: normal PNG", l.layer.name());
        let smp = base.texture().sampler();
        assert_eq!(
            smp.min_filter(),
            Some(gltf::texture::MinFilter::LinearMipmapLinear)
        );
    }
    let dir = std::env::temp_dir().join(format!("stdgen-bake-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("baked.glb");
    std::fs::write(&out, &bytes).unwrap();
    let validator = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/gltf-validate");
    if std::path::Path::new(validator)
        .join("node_modules/gltf-validator")
        .exists()
    {
        let v = Command::new("node")
            .arg(format!("{validator}/validate.mjs"))
            .arg(&out)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&v.stdout);
        println!("{text}");
        assert!(
            v.status.success() && text.contains("0 errors, 0 warnings"),
            "{text}"
        );
    } else {
        println!("glTF validator not installed: skipped");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Without textures the character is the same (meshes, UVs) and its GLB has COLOR_0 and no material,
/// image or TANGENT, byte for byte the GLB of the textured character with its textures dropped.
#[test]
fn texture_bake_off_keeps_the_glb_as_before() {
    with_gpu(|gpu| {
        let rc = ReferenceCharacter::default();
        let mut o = options(false);
        o.layers = vec![Layer::Body];
        let plain = pipeline::generate(gpu, &rc, &o, &mut |_, _| true).unwrap();
        o.textures = Some(TextureOptions {
            size: 64,
            gutter: 4,
        });
        let mut baked = pipeline::generate(gpu, &rc, &o, &mut |_, _| true).unwrap();
        assert!(plain.layers[0].textures.is_none());
        assert!(baked.stats.stages.iter().any(|s| s.name == "bake"));
        assert!(!plain.stats.stages.iter().any(|s| s.name == "bake"));
        assert_eq!(
            plain.layers[0].mesh, baked.layers[0].mesh,
            "the bake changes no mesh"
        );
        let bytes = stdgen::export::to_glb(&plain).unwrap();
        let (doc, buffers, images) = gltf::import_slice(&bytes).unwrap();
        assert!(
            images.is_empty()
                && doc.materials().next().is_none()
                && doc.textures().next().is_none()
        );
        let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
        let r = prim.reader(|b| Some(&buffers[b.index()]));
        assert!(r.read_colors(0).is_some() && r.read_tangents().is_none());
        for l in &mut baked.layers {
            l.textures = None;
        }
        assert_eq!(stdgen::export::to_glb(&baked).unwrap(), bytes);
    });
}

/// Texture sizes 0, 3, 5000 (and a gutter of 2) are errors naming the value, through the options and the
/// CLI, which then writes nothing; the CLI's --texture-size bakes and --no-textures does not.
#[test]
fn texture_bake_bad_sizes_are_named_errors() {
    for size in [0u32, 3, 15, 4097, 5000] {
        let o = GenerateOptions {
            triangles: TriangleBudget::game(),
            textures: Some(TextureOptions { size, gutter: 8 }),
            ..Default::default()
        };
        let e = o.validate().unwrap_err();
        assert!(matches!(e, stdgen::Error::InvalidArgument(_)));
        assert!(
            e.message().contains(&format!("texture size {size} ")),
            "{}",
            e.message()
        );
    }
    let e = TextureOptions {
        size: 64,
        gutter: 2,
    }
    .validate()
    .unwrap_err();
    assert!(e.message().contains("gutter of 2"), "{}", e.message());
    for ok in [16u32, 1024, 4096] {
        TextureOptions {
            size: ok,
            gutter: 8,
        }
        .validate()
        .unwrap();
    }
    let dir = std::env::temp_dir().join(format!("stdgen-bake-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for size in ["0", "3", "5000"] {
        let out = dir.join(format!("bad-{size}.glb"));
        let r = Command::new(env!("CARGO_BIN_EXE_stdgen"))
            .args([
                "generate",
                "--grid",
                "16x16x24",
                "--texture-size",
                size,
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "--texture-size {size} accepted");
        assert!(
            err.contains(&format!("texture size {size} ")),
            "--texture-size {size}: {err}"
        );
        assert!(!out.exists());
    }
    // --texture-size bakes (images in the file); --no-textures keeps the atlas and the vertex colours.
    for (extra, images) in [(None, 6usize), (Some("--no-textures"), 0)] {
        let out = dir.join("ok.glb");
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_stdgen"));
        cmd.args([
            "generate",
            "--grid",
            "32x32x48",
            "--triangles",
            "2000",
            "--texture-size",
            "128",
            "--out",
        ])
        .arg(&out);
        cmd.args(extra);
        let r = cmd.output().unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let (doc, buffers, imgs) = gltf::import(&out).unwrap();
        let face = doc
            .materials()
            .filter(|m| matches!(m.name(), Some("iris" | "brow_lash")))
            .count();
        assert_eq!(imgs.len(), images + face, "{extra:?}");
        for mesh in doc.meshes() {
            let prim = mesh.primitives().next().unwrap();
            let r = prim.reader(|b| Some(&buffers[b.index()]));
            assert!(r.read_tex_coords(0).is_some());
            assert_eq!(r.read_colors(0).is_some(), images == 0, "{extra:?}");
            assert_eq!(r.read_tangents().is_some(), images > 0, "{extra:?}");
        }
        std::fs::remove_file(&out).unwrap();
    }
    std::fs::remove_dir_all(&dir).ok();
}
