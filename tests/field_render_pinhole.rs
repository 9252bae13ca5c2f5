//! The pinhole camera of src/field/render.rs built from the model's input cameras, and the frame those
//! cameras' world lives in: it is the model frame the fields are evaluated in (z up, facing +x, unscaled).
//! Known model points of the analytic character project onto its silhouette in each of the six views (a
//! point deep inside a part lands on a hit pixel whose surface lies in front of it; points well off the
//! figure land on background), the character's left (+y) shows on the right of the front view and on the
//! left of the back view, and every hit point re-projects onto its own pixel centre.

use stdgen::field::reference::ReferenceCharacter;
use stdgen::field::render::{render, Camera, PinholeCamera, TraceOptions, BACKGROUND, INPUT_REACH};
use stdgen::field::Field;
use stdgen::field::FieldSample;
use stdgen::nn::cameras::{INPUT_CAMERAS, N_VIEWS};

/// Points inside the character, each at least `depth` inside its part (sphere centres of the analytic
/// character minus nothing: the depth is the part's radius), with a name for messages.
const INSIDE: [(&str, [f32; 3], f32); 6] = [
    ("head centre", [0.0, 0.0, 0.66], 0.135),
    ("chest centre", [0.0, 0.0, 0.25], 0.125),
    ("pelvis centre", [0.0, 0.0, -0.04], 0.115),
    ("left wrist", [0.0, 0.5085, -0.0235], 0.027),
    ("right wrist", [0.0, -0.5085, -0.0235], 0.027),
    ("left knee", [0.0, 0.085, -0.5], 0.046),
];

/// Points at least 0.2 units away from the figure, with the views that see them against the background:
/// above the head and below the feet (all views), beside the head (the front and back views).
const OUTSIDE: [([f32; 3], &[usize]); 4] = [
    ([0.0, 0.0, 1.15], &[0, 1, 2, 3, 4, 5]),
    ([0.0, 0.0, -1.15], &[0, 1, 2, 3, 4, 5]),
    ([0.0, 0.85, 0.5], &[0, 3]),
    ([0.0, -0.85, 0.5], &[0, 3]),
];

fn sdf(p: [f32; 3]) -> f32 {
    let mut s = [FieldSample::default()];
    ReferenceCharacter::new().eval_points_cpu(&[p], &mut s);
    s[0].sdf
}

#[test]
fn field_render_pinhole_input_cameras_see_the_model_frame() {
    let size = 96;
    let c = ReferenceCharacter::new();
    let opts = TraceOptions::default();
    for (v, row) in INPUT_CAMERAS.iter().enumerate() {
        let cam = input_view(v, size);
        assert_eq!(
            cam,
            PinholeCamera::from_input_camera(row, size, size, 1.6).unwrap()
        );
        let r = render(&c, &cam, &opts).unwrap();
        let px = |p: [f32; 3]| {
            let ([x, y], t) = cam.project(p);
            assert!(
                x >= 0.0 && y >= 0.0 && x < size as f32 && y < size as f32,
                "view {v}: {p:?} at {x},{y}"
            );
            ((y as u32 * size + x as u32) as usize, t)
        };
        for (name, p, inside) in INSIDE {
            assert!(sdf(p) <= -0.8 * inside, "{name} is not inside the figure");
            let (q, t) = px(p);
            assert_ne!(
                r.classes[q], BACKGROUND,
                "view {v}: {name} projects onto background"
            );
            // The ray through the pixel centre passes within half a pixel of p (0.013 units here), far less
            // than the part's radius: it enters the surface before reaching p.
            assert!(
                r.depth[q] < t,
                "view {v}: {name}: surface at {} behind the point at {t}",
                r.depth[q]
            );
            assert!(
                r.depth[q] > t - 1.2,
                "view {v}: {name}: surface at {} far in front of {t}",
                r.depth[q]
            );
        }
        for (p, views) in OUTSIDE {
            assert!(sdf(p) > 0.2);
            if !views.contains(&v) {
                continue;
            }
            let (q, _) = px(p);
            assert_eq!(
                r.classes[q], BACKGROUND,
                "view {v}: {p:?} off the figure hits it"
            );
        }
        // Every hit re-projects onto its own pixel centre at its own depth.
        let mut hits = 0;
        for j in 0..size {
            for i in 0..size {
                let Some(h) = r.hit_point(i, j) else { continue };
                hits += 1;
                let ([x, y], t) = Camera::Pinhole(cam).project(h);
                let q = (j * size + i) as usize;
                assert!(
                    (x - i as f32 - 0.5).abs() < 2e-3 && (y - j as f32 - 0.5).abs() < 2e-3,
                    "view {v}: pixel {i},{j} re-projects to {x},{y}"
                );
                assert!(
                    (t - r.depth[q]).abs() < 1e-4,
                    "view {v}: depth {t} vs {}",
                    r.depth[q]
                );
                assert!(sdf(h).abs() < 2e-3, "view {v}: hit {h:?} off the surface");
            }
        }
        // The figure (1.83 tall, 1.15 across the arms, 0.3 deep) covers 5-50% of the 2.4-unit image.
        let frac = hits as f32 / (size * size) as f32;
        assert!(
            (0.05..0.5).contains(&frac),
            "view {v}: {frac} of the pixels hit"
        );
    }
}

#[test]
fn field_render_pinhole_handedness_of_front_side_and_back_views() {
    let size = 64;
    let left_hand = [0.0, 0.5721, -0.0871];
    let nose = [0.2, 0.0, 0.62];
    let x = |v: usize, p: [f32; 3]| input_view(v, size).project(p).0[0];
    let mid = size as f32 / 2.0;
    // Front (view 0, at +x): image right is the character's left (+y).
    assert!(x(0, left_hand) > mid + 10.0, "front: {}", x(0, left_hand));
    // Back (view 3, at -x): the character's left is on the image left.
    assert!(x(3, left_hand) < mid - 10.0, "back: {}", x(3, left_hand));
    // Left side (view 2, at +y, azimuth 90): the character faces image left.
    assert!(x(2, nose) < mid - 2.0, "left side: {}", x(2, nose));
    // Right side (view 4, azimuth 270): it faces image right.
    assert!(x(4, nose) > mid + 2.0, "right side: {}", x(4, nose));
    // Image down is -z in every view.
    for v in 0..N_VIEWS {
        let cam = input_view(v, size);
        assert!(cam.project([0.0, 0.0, 0.6]).0[1] < cam.project([0.0, 0.0, -0.6]).0[1]);
        let p = cam.position;
        assert!(
            (p[0].hypot(p[1]) - 4.4765625).abs() < 2e-3 && p[2].abs() < 1e-6,
            "view {v}: {p:?}"
        );
    }
}

#[test]
fn field_render_pinhole_refuses_bad_cameras() {
    let mut row = INPUT_CAMERAS[0];
    let e = PinholeCamera::from_input_camera(&row, 0, 5, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("0x5"), "{e}");
    row[12] = -1.0;
    let e = PinholeCamera::from_input_camera(&row, 5, 5, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("fx -1"), "{e}");
    row[12] = f32::NAN;
    let e = PinholeCamera::from_input_camera(&row, 5, 5, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("NaN"), "{e}");
    let mut row = INPUT_CAMERAS[0];
    row[0] = 0.0;
    row[4] = 0.0;
    row[8] = 0.0;
    let e = PinholeCamera::from_input_camera(&row, 5, 5, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("axis x has length 0"), "{e}");
    let e = PinholeCamera::from_input_camera(&[0.0; 16], 5, 5, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("fx 0 fy 0"), "{e}");
}

/// Input view `v` of the model at `size` x `size` pixels.
fn input_view(v: usize, size: u32) -> PinholeCamera {
    PinholeCamera::from_input_camera(&INPUT_CAMERAS[v], size, size, INPUT_REACH).unwrap()
}
