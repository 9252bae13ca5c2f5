//! Colour spaces: a field says how its colour is encoded (`Field::colour_space`), and every consumer
//! honours it. The check wraps the analytic reference character (linear) in a field that hands out the
//! very same numbers but calls them sRGB: the CPU render, the baked base colour texture and the GLB's
//! `COLOR_0` (linear in glTF) must then differ from the reference's by exactly the sRGB curve, while the
//! mesh keeps the field's numbers and the character names their colour space.

// Test loops index several arrays by vertex.
#![allow(clippy::needless_range_loop)]

mod support;

use stdgen::field::render::{reference_face_camera, render, TraceOptions};
use stdgen::field::{
    linear_to_srgb8, srgb8_to_linear, srgb_to_linear, ColourSpace, DeviceField, Field, FieldSample,
    GridSpec, Layer, ReferenceCharacter, N_CUBE_WEIGHTS,
};
use stdgen::gpu::Gpu;
use stdgen::pipeline::bake::TextureOptions;
use stdgen::pipeline::{self, GenerateOptions, TriangleBudget};
use support::gpu::with_gpu;

/// The reference character's numbers, declared sRGB.
struct CalledSrgb(ReferenceCharacter);

impl Field for CalledSrgb {
    fn name(&self) -> &str {
        "called-srgb"
    }
    fn colour_space(&self) -> ColourSpace {
        ColourSpace::Srgb
    }
    fn eval_points_cpu(&self, points: &[[f32; 3]], out: &mut [FieldSample]) {
        self.0.eval_points_cpu(points, out)
    }
    fn cube_weights_cpu(&self, grid: &GridSpec, cubes: &[u32], out: &mut [[f32; N_CUBE_WEIGHTS]]) {
        self.0.cube_weights_cpu(grid, cubes, out)
    }
    fn device<'f>(&'f self, gpu: &Gpu) -> stdgen::Result<Box<dyn DeviceField + 'f>> {
        self.0.device(gpu)
    }
}

#[test]
fn colour_space_conversions_round_trip_every_byte() {
    for b in 0..=255u8 {
        assert_eq!(linear_to_srgb8(srgb8_to_linear(b)), b, "byte {b}");
        let x = f32::from(b) / 255.0;
        assert_eq!(ColourSpace::Srgb.to_srgb8(x), b, "sRGB value {x}");
        assert_eq!(
            ColourSpace::Linear.to_srgb8(srgb_to_linear(x)),
            b,
            "linear of {x}"
        );
        assert_eq!(ColourSpace::Linear.to_linear(x), x);
        assert!((ColourSpace::Srgb.to_linear(x) - srgb8_to_linear(b)).abs() < 1e-6);
    }
    // Out of range and NaN clamp instead of wrapping.
    assert_eq!(linear_to_srgb8(2.0), 255);
    assert_eq!(linear_to_srgb8(-1.0), 0);
    assert_eq!(linear_to_srgb8(f32::NAN), 0);
    assert_eq!(ColourSpace::Srgb.to_srgb8(f32::NAN), 0);
    assert_eq!(srgb_to_linear(f32::NAN), 0.0);
}

#[test]
fn colour_space_render_stores_an_srgb_field_as_it_is() {
    let rc = ReferenceCharacter::new();
    let cam = reference_face_camera(37).unwrap();
    let opts = TraceOptions::default();
    let lin = render(&rc, &cam, &opts).unwrap();
    let srgb = render(&CalledSrgb(ReferenceCharacter::new()), &cam, &opts).unwrap();
    let mut s = vec![FieldSample::default(); 1];
    let mut hits = 0;
    for r in 0..lin.classes.len() {
        assert_eq!(lin.rgba[4 * r + 3], srgb.rgba[4 * r + 3]);
        if lin.rgba[4 * r + 3] == 0 {
            continue;
        }
        hits += 1;
        let (i, j) = (r as u32 % cam.width, r as u32 / cam.width);
        let p = cam.model_point(i as f32 + 0.5, j as f32 + 0.5, lin.depth[r]);
        rc.eval_points_cpu(&[p], &mut s);
        for k in 0..3 {
            assert_eq!(
                lin.rgba[4 * r + k],
                linear_to_srgb8(s[0].rgb[k]),
                "pixel {i},{j}"
            );
            let want = (s[0].rgb[k].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
            assert_eq!(srgb.rgba[4 * r + k], want, "pixel {i},{j}");
        }
    }
    assert!(hits > 500, "only {hits} pixels hit the face");
}

#[test]
fn colour_space_bake_and_vertex_colours_honour_the_field() {
    with_gpu(|gpu| {
        let tex = TextureOptions {
            size: 128,
            gutter: 4,
        };
        let opts = GenerateOptions {
            grid: [40, 40, 60],
            layers: vec![Layer::Body],
            triangles: TriangleBudget {
                per_level: [3000; 5],
            },
            textures: Some(tex),
            ..Default::default()
        };
        let lin =
            pipeline::generate(gpu, &ReferenceCharacter::new(), &opts, &mut |_, _| true).unwrap();
        let called = CalledSrgb(ReferenceCharacter::new());
        let srgb = pipeline::generate(gpu, &called, &opts, &mut |_, _| true).unwrap();
        let (a, b) = (&lin.layers[0], &srgb.layers[0]);
        assert_eq!(a.mesh.positions, b.mesh.positions, "same field, same mesh");
        assert!(a.mesh.n_triangles() > 1000);
        // Vertex colours keep the field's numbers, and the character says how they are encoded.
        assert_eq!(a.mesh.colors, b.mesh.colors);
        assert_eq!(lin.colour_space, ColourSpace::Linear);
        assert_eq!(srgb.colour_space, ColourSpace::Srgb);
        // The GLB's COLOR_0 (written without textures) is linear: the sRGB field's numbers linearised.
        let colour_0 = |c: &stdgen::pipeline::Character| {
            let mut c = c.clone();
            for l in &mut c.layers {
                l.textures = None;
            }
            let bytes = stdgen::export::to_glb(&c).unwrap();
            let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
            let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
            let r = prim.reader(|b| Some(&buffers[b.index()]));
            r.read_colors(0)
                .unwrap()
                .into_rgba_f32()
                .collect::<Vec<_>>()
        };
        let (ga, gb) = (colour_0(&lin), colour_0(&srgb));
        assert_eq!(ga.len(), a.mesh.colors.len());
        let mut worst = 0f32;
        for i in 0..ga.len() {
            for k in 0..3 {
                // COLOR_0 is 8-bit normalised: half a level of rounding.
                assert!(
                    (ga[i][k] - a.mesh.colors[i][k].clamp(0.0, 1.0)).abs() <= 0.5 / 255.0 + 1e-6
                );
                let want = srgb_to_linear(b.mesh.colors[i][k]);
                worst = worst.max((gb[i][k] - want).abs());
            }
        }
        assert!(
            worst <= 0.5 / 255.0 + 1e-6,
            "COLOR_0 off the linearised colour by {worst}"
        );
        // The base colour texture: encoded from linear, stored as it is from sRGB.
        let (ta, tb) = (
            &a.textures.as_ref().unwrap().base_color.rgba,
            &b.textures.as_ref().unwrap().base_color.rgba,
        );
        let cov = &a.textures.as_ref().unwrap().coverage;
        let mut n = 0;
        let mut off = 0;
        for (k, &c) in cov.iter().enumerate() {
            if c != 1 {
                continue;
            }
            n += 1;
            for ch in 0..3 {
                // ta = srgb8(x), tb = round(255 x): tb is 255 * the linear value of ta, to the sRGB byte's
                // quantisation (half a byte times the curve's largest slope 2.28, plus rounding: < 2).
                let x = srgb8_to_linear(ta[4 * k + ch]) * 255.0;
                if (f32::from(tb[4 * k + ch]) - x).abs() > 2.0 {
                    off += 1;
                }
            }
        }
        assert!(n > 1000, "{n} covered texels");
        assert_eq!(
            off, 0,
            "{off} of {n} texel channels differ by more than 2 levels"
        );
    });
}
