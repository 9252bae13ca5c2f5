//! The CPU orthographic renderer (src/field/render.rs) against `eval_points_cpu` directly: every pixel's
//! first hit along its ray (dense samples before it are all outside), its colour and class from the
//! field at the hit point, misses stay outside; the camera transform round-trips; bad settings are named.

use stdgen::field::reference::ReferenceCharacter;
use stdgen::field::render::{
    linear_to_srgb8, reference_face_camera, render, sample_class, OrthoCamera, TraceOptions,
    BACKGROUND,
};
use stdgen::field::{Field, FieldSample, CLASS_FACE, CLASS_HAIR};

/// Dense ray samples: a surface thinner than this could be missed by the check, not by the renderer.
const STEP: f32 = 0.002;

#[test]
fn field_render_matches_eval_points_on_the_whole_character() {
    let c = ReferenceCharacter::new();
    // Odd sizes; the whole figure (1.9 units tall) at 0.03 units a pixel.
    let cam = OrthoCamera::front([0.0, 0.0, -0.01], 0.03, 47, 65).unwrap();
    let opts = TraceOptions::default();
    let r = render(&c, &cam, &opts).unwrap();
    let (mut hits, mut misses) = (0, 0);
    for j in 0..cam.height {
        for i in 0..cam.width {
            let q = (j * cam.width + i) as usize;
            let t_end = if r.depth[q].is_finite() {
                r.depth[q] - 2.0 * opts.hit_epsilon
            } else {
                cam.max_depth
            };
            // Every dense sample before the hit (or along the whole ray for a miss) is outside.
            let n = (t_end / STEP) as usize;
            let pts: Vec<[f32; 3]> = (0..n)
                .map(|k| cam.model_point(i as f32 + 0.5, j as f32 + 0.5, k as f32 * STEP))
                .collect();
            let mut s = vec![FieldSample::default(); pts.len()];
            c.eval_points_cpu(&pts, &mut s);
            if let Some(k) = s.iter().position(|s| s.sdf < 0.0) {
                panic!(
                    "pixel ({i}, {j}): inside at depth {} before the hit at {}",
                    k as f32 * STEP,
                    r.depth[q]
                );
            }
            match r.hit_point(i, j) {
                Some(p) => {
                    hits += 1;
                    let mut s = [FieldSample::default()];
                    c.eval_points_cpu(&[p], &mut s);
                    assert!(
                        s[0].sdf.abs() <= 2.0 * opts.hit_epsilon,
                        "pixel ({i}, {j}): sdf {} at the hit",
                        s[0].sdf
                    );
                    let want: Vec<u8> = s[0].rgb.iter().map(|v| linear_to_srgb8(*v)).collect();
                    assert_eq!(&r.rgba[4 * q..4 * q + 3], &want[..], "pixel ({i}, {j})");
                    assert_eq!(r.rgba[4 * q + 3], 255);
                    assert_eq!(r.classes[q], sample_class(&s[0]));
                }
                None => {
                    misses += 1;
                    assert_eq!(r.rgba[4 * q + 3], 0);
                    assert_eq!(r.classes[q], BACKGROUND);
                }
            }
        }
    }
    println!("{hits} hits, {misses} misses");
    // The figure covers a fair share of the frame and leaves the corners empty.
    assert!(hits > 300 && misses > 1000, "{hits} hits, {misses} misses");
    assert!(r.hit_point(0, 0).is_none() && r.hit_point(46, 64).is_none());
}

#[test]
fn field_render_of_the_face_crop_has_face_skin_hair_and_eyes() {
    let c = ReferenceCharacter::new();
    let cam = reference_face_camera(129).unwrap();
    let r = render(&c, &cam, &TraceOptions::default()).unwrap();
    // The eye centre pixels are painted eyes on face skin; the top centre is hair; a corner is empty.
    let p = c.params;
    for sign in [-1.0f32, 1.0] {
        let (px, _) = cam.project([0.1, sign * p.eye_c[0], p.eye_c[1]]);
        let (i, j) = (px[0] as u32, px[1] as u32);
        let q = (j * 129 + i) as usize;
        assert_eq!(r.classes[q], CLASS_FACE as u8);
        let h = r.hit_point(i, j).unwrap();
        assert!(h[0] > 0.1, "{h:?}: not on the front of the face");
        assert_ne!(c.face_part(h), stdgen::field::reference::FacePart::Skin);
    }
    let (px, _) = cam.project([0.0, 0.0, 0.8]);
    assert_eq!(
        r.classes[(px[1] as u32 * 129 + px[0] as u32) as usize],
        CLASS_HAIR as u8
    );
    assert_eq!(r.classes[0], BACKGROUND);
}

#[test]
fn field_render_camera_round_trips_and_orbits() {
    let cam = OrthoCamera::orbit(45.0, [0.0, 0.0, 0.1], 0.01, 33, 21, 0.8).unwrap();
    for &(x, y, t) in &[
        (0.5f32, 0.5f32, 0.0f32),
        (16.5, 10.5, 0.7),
        (32.0, 3.0, 1.3),
    ] {
        let p = cam.model_point(x, y, t);
        let (q, d) = cam.project(p);
        assert!(
            (q[0] - x).abs() < 1e-3 && (q[1] - y).abs() < 1e-3 && (d - t).abs() < 1e-5,
            "{q:?} {d}"
        );
        let m = cam.pixel_to_model();
        for k in 0..3 {
            let v = m[k][0] * x + m[k][1] * y + m[k][2] * t + m[k][3];
            assert!((v - p[k]).abs() < 1e-5);
        }
    }
    // The image centre's ray passes through the centre point; azimuth 0 looks along -x with right = +y.
    let mid = cam.model_point(16.5, 10.5, 0.8);
    assert!(
        mid.iter()
            .zip([0.0, 0.0, 0.1])
            .all(|(a, b)| (a - b).abs() < 1e-5),
        "{mid:?}"
    );
    let f = OrthoCamera::front([0.0; 3], 0.01, 3, 3).unwrap();
    assert_eq!(
        (f.forward, f.right, f.down),
        ([-1.0, -0.0, 0.0], [-0.0, 1.0, 0.0], [0.0, 0.0, -1.0])
    );
}

#[test]
fn field_render_bad_settings_are_named() {
    let e = OrthoCamera::front([0.0; 3], 0.01, 0, 5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("0x5"), "{e}");
    let e = OrthoCamera::front([0.0; 3], f32::NAN, 5, 5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("NaN"), "{e}");
    let cam = OrthoCamera::front([0.0; 3], 0.01, 5, 5).unwrap();
    let opts = TraceOptions {
        hit_epsilon: 0.0,
        ..Default::default()
    };
    let e = render(&ReferenceCharacter::new(), &cam, &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("epsilon 0"), "{e}");
    assert!(reference_face_camera(0)
        .unwrap_err()
        .to_string()
        .contains("size 0"));
}
