//! Colour spaces: a field says how its colour is encoded (`Field::colour_space`), and every consumer
//! honours it. The check wraps the analytic reference character (linear) in a field that hands out the
//! very same numbers but calls them sRGB: the CPU render, the baked base colour texture and the vertex
//! colours (linear, glTF's COLOR_0) must then differ from the reference's by exactly the sRGB curve.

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
        // Vertex colours are linear: the sRGB field's numbers linearised.
        let mut worst = 0f32;
        for (ca, cb) in a.mesh.colors.iter().zip(&b.mesh.colors) {
            for k in 0..3 {
                worst = worst.max((srgb_to_linear(ca[k]) - cb[k]).abs());
            }
            assert_eq!(cb[3], 1.0);
        }
        assert!(worst < 1e-6, "vertex colour off by {worst}");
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
