//! The learned-model slot at the Rust level (src/face/external.rs, CPU only): a procedurally drawn face
//! is decomposed classically and its own three layers fed back (eye masks, iris ellipses and gaze
//! contract come back exactly); an iris layer drawn shifted moves the fitted iris and the travel by the
//! shift; a closed-eye face (classically unavailable) gets a gaze contract from an open-eye model's
//! layers; bad layers (wrong length, translucent base skin, transparent or single iris, no eye white)
//! are named errors.

use stdgen::face::{decompose, from_layers, ExternalLayers, FaceInput, FaceLayers, FaceOutcome};

const SKIN: [u8; 3] = [252, 232, 220];
const SCLERA: [u8; 3] = [246, 248, 255];
const LASH: [u8; 3] = [40, 24, 30];
const PUPIL: [u8; 3] = [20, 18, 40];
const IRIS: [u8; 3] = [60, 110, 220];
const BROW: [u8; 3] = [120, 70, 60];
const W: u32 = 161;
const H: u32 = 181;

/// A face (elliptical class-1 skin on a background of class 255) with two mirrored eyes: sclera, an
/// iris with pupil and highlight, an upper lash line over the iris top (closed: the lash line only), and
/// brows. Eye centre (image-left) at (52, 82), opening 18 x 12, iris 7.5 x 10.
fn draw(open: bool) -> (Vec<u8>, Vec<u8>) {
    let n = (W * H) as usize;
    let mut rgba = vec![0u8; 4 * n];
    let mut classes = vec![255u8; n];
    let cx = W as f32 / 2.0;
    for j in 0..H {
        for i in 0..W {
            let p = (j * W + i) as usize;
            let (x, y) = (i as f32 + 0.5, j as f32 + 0.5);
            if ((x - cx) / (0.45 * W as f32)).powi(2)
                + ((y - 0.5 * H as f32) / (0.48 * H as f32)).powi(2)
                >= 1.0
            {
                continue;
            }
            classes[p] = 1;
            let xf = if x > cx { 2.0 * cx - x } else { x };
            let (u, v) = (xf - 52.0, y - 82.0);
            let r = ((u / 18.0).powi(2) + (v / 12.0).powi(2)).sqrt();
            let mut c = SKIN;
            let lash = v <= -0.2 * 12.0 && (0.7..=1.15).contains(&r);
            let closed_lash = !open && v.abs() <= 0.12 * 12.0 + 1.0 && u.abs() <= 18.0;
            if (open && lash) || closed_lash {
                c = LASH;
            } else if open && r < 1.0 {
                let (iu, iv) = (u - 0.5, v - 0.5);
                let ir = ((iu / 7.5).powi(2) + (iv / 10.0).powi(2)).sqrt();
                let hl = ((iu + 2.2).powi(2) + (iv + 4.0).powi(2)).sqrt() < 1.7;
                c = if ir >= 1.0 {
                    SCLERA
                } else if hl {
                    [255, 255, 255]
                } else if ir < 0.42 {
                    PUPIL
                } else {
                    IRIS
                };
            } else if (v + 24.0).abs() < 1.5 && u.abs() < 16.0 {
                c = BROW;
            }
            rgba[4 * p..4 * p + 3].copy_from_slice(&c);
            rgba[4 * p + 3] = 255;
        }
    }
    (rgba, classes)
}

fn input<'a>(rgba: &'a [u8], classes: &'a [u8]) -> FaceInput<'a> {
    FaceInput {
        width: W,
        height: H,
        rgba,
        classes: Some(classes),
        projection: None,
    }
}

fn classical(rgba: &[u8], classes: &[u8]) -> Box<FaceLayers> {
    match decompose(&input(rgba, classes)).unwrap() {
        FaceOutcome::Layers(l) => l,
        FaceOutcome::Unavailable(r, m) => panic!("unavailable: {r:?}: {m}"),
    }
}

fn ext<'a>(l: &'a FaceLayers) -> ExternalLayers<'a> {
    ExternalLayers {
        brow_lash: &l.brow_lash,
        base_skin: &l.base_skin,
        iris: &l.iris,
    }
}

/// `rgba` moved `dx` pixels to the right (transparent where nothing moves in).
fn shifted(rgba: &[u8], dx: i64) -> Vec<u8> {
    let mut out = vec![0u8; rgba.len()];
    for y in 0..H as i64 {
        for x in 0..W as i64 {
            let sx = x - dx;
            if (0..W as i64).contains(&sx) {
                let (p, q) = ((y * W as i64 + x) as usize, (y * W as i64 + sx) as usize);
                out[4 * p..4 * p + 4].copy_from_slice(&rgba[4 * q..4 * q + 4]);
            }
        }
    }
    out
}

#[test]
fn face_external_round_trip_gives_the_classical_result_back() {
    let (rgba, classes) = draw(true);
    let l = classical(&rgba, &classes);
    assert_eq!(l.gaze.eyes.len(), 2);
    let again = from_layers(&input(&rgba, &classes), &ext(&l)).unwrap();
    // The openings, ellipses and the whole gaze contract are the same: the shared code sees the same
    // pixels (bound: exact equality).
    assert_eq!(again.eye_mask, l.eye_mask, "eye-opening masks differ");
    assert_eq!(again.gaze, l.gaze);
    assert_eq!(again.iris, l.iris);
    assert_eq!(again.brow_lash, l.brow_lash);
    assert_eq!(again.base_skin, l.base_skin);
}

#[test]
fn face_external_shifted_iris_moves_the_ellipse_and_the_travel() {
    let (rgba, classes) = draw(true);
    let l = classical(&rgba, &classes);
    // The iris layer drawn 2 pixels to the image's right; the base skin keeps its eye whites.
    let iris = shifted(&l.iris, 2);
    let layers = ExternalLayers {
        iris: &iris,
        ..ext(&l)
    };
    let m = from_layers(&input(&rgba, &classes), &layers).unwrap();
    for (a, b) in l.gaze.eyes.iter().zip(&m.gaze.eyes) {
        let d = b.iris_centre_px[0] - a.iris_centre_px[0];
        // Bound: the fitted centre moves by the shift within 0.75 pixel (the lids clip the moved iris
        // differently), vertically by under 0.75 pixel.
        assert!(
            (d - 2.0).abs() < 0.75,
            "iris centre moved {d} px, not 2: {a:?} -> {b:?}"
        );
        assert!((b.iris_centre_px[1] - a.iris_centre_px[1]).abs() < 0.75);
        // Travel: 2 pixels less to the right, 2 more to the left (whole pixels, +-1 for the clipping).
        let (ta, tb) = (a.travel_px, b.travel_px);
        assert!(
            (ta.right as i64 - 2 - tb.right as i64).abs() <= 1,
            "right {ta:?} -> {tb:?}"
        );
        assert!(
            (ta.left as i64 + 2 - tb.left as i64).abs() <= 1,
            "left {ta:?} -> {tb:?}"
        );
        assert_eq!(a.eye_centre_px, b.eye_centre_px, "the opening did not move");
    }
    // A different iris colour changes the layer, not the geometry.
    let mut green = l.iris.clone();
    for px in green.chunks_mut(4).filter(|p| p[3] != 0) {
        px[0] /= 2;
        px[1] = 200;
    }
    let g = from_layers(
        &input(&rgba, &classes),
        &ExternalLayers {
            iris: &green,
            ..ext(&l)
        },
    )
    .unwrap();
    assert_eq!(g.gaze, l.gaze);
    assert_eq!(g.iris, green);
}

#[test]
fn face_external_layers_make_closed_eyes_available() {
    let (closed, classes) = draw(false);
    match decompose(&input(&closed, &classes)).unwrap() {
        FaceOutcome::Unavailable(..) => {}
        FaceOutcome::Layers(_) => panic!("closed eyes were found classically"),
    }
    let (open, _) = draw(true);
    let model = classical(&open, &classes);
    let l = from_layers(&input(&closed, &classes), &ext(&model)).unwrap();
    assert!(l.gaze.available && l.gaze.eyes.len() == 2);
    assert_eq!(l.gaze.eyes, model.gaze.eyes);
}

#[test]
fn face_external_bad_layers_are_named_errors() {
    let (rgba, classes) = draw(true);
    let l = classical(&rgba, &classes);
    let inp = input(&rgba, &classes);
    let err = |layers: ExternalLayers<'_>| from_layers(&inp, &layers).unwrap_err().to_string();

    let short = &l.iris[..l.iris.len() - 4];
    let e = err(ExternalLayers {
        iris: short,
        ..ext(&l)
    });
    assert!(
        e.contains("iris") && e.contains(&format!("{}", short.len())),
        "{e}"
    );

    let mut translucent = l.base_skin.clone();
    let p = (82 * W + 80) as usize;
    translucent[4 * p + 3] = 200;
    let e = err(ExternalLayers {
        base_skin: &translucent,
        ..ext(&l)
    });
    assert!(
        e.contains("base_skin") && e.contains("alpha 200") && e.contains("(80, 82)"),
        "{e}"
    );

    let clear = vec![0u8; l.iris.len()];
    let e = err(ExternalLayers {
        iris: &clear,
        ..ext(&l)
    });
    assert!(e.contains("iris") && e.contains("no opaque pixel"), "{e}");

    // Only the image-left iris.
    let mut one = l.iris.clone();
    for y in 0..H as usize {
        for x in (W as usize / 2)..W as usize {
            one[4 * (y * W as usize + x) + 3] = 0;
        }
    }
    let e = err(ExternalLayers {
        iris: &one,
        ..ext(&l)
    });
    assert!(e.contains("one opaque region"), "{e}");

    // A base skin without eye whites.
    let mut plain = l.base_skin.clone();
    for px in plain.chunks_mut(4).filter(|p| p[3] == 255) {
        px[..3].copy_from_slice(&SKIN);
    }
    let e = err(ExternalLayers {
        base_skin: &plain,
        ..ext(&l)
    });
    assert!(e.contains("no eye white under the image-left iris"), "{e}");
}
