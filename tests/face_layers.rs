//! The face decomposition (src/face/) against known truth: procedurally drawn anime eyes (several iris
//! colours and sizes, the lash line covering the iris top) and the analytic reference character's front
//! render (truth from `face_part`); clean eye whites; closed and hidden eyes; the gaze travel; bad input;
//! the `stdgen face` command.

use stdgen::face::color::{delta_e, srgb8_to_lab};
use stdgen::face::{decompose, Ellipse, FaceInput, FaceLayers, FaceOutcome, Unavailable};
use stdgen::field::reference::{FacePart, ReferenceCharacter};
use stdgen::field::render::{reference_face_camera, render, TraceOptions};

/// Iris IoU bound (fitted ellipse vs truth, raster of pixel centres).
const MIN_IOU: f32 = 0.9;
/// Iris centre error bound, pixels.
const MAX_CENTRE_PX: f32 = 1.0;
/// A base_skin pixel inside an eye opening is iris-coloured when it is within this CIE76 distance of
/// the iris colour.
const IRIS_COLOUR_DE: f32 = 15.0;

/// One procedurally drawn eye (pixels; the image-left eye, the other is mirrored).
#[derive(Clone, Copy, Debug)]
struct EyeSpec {
    centre: [f32; 2],
    opening: [f32; 2],
    iris_off: [f32; 2],
    iris: [f32; 2],
    iris_rgb: [u8; 3],
    lash_r0: f32,
}

const SKIN: [u8; 3] = [252, 232, 220];
const SCLERA: [u8; 3] = [246, 248, 255];
const LASH: [u8; 3] = [40, 24, 30];
const PUPIL: [u8; 3] = [20, 18, 40];
const BROW: [u8; 3] = [120, 70, 60];
const HAIR: [u8; 3] = [90, 50, 30];

#[derive(Clone, Copy, PartialEq, Debug)]
enum Drawn {
    Skin,
    Sclera,
    Iris,
    Lash,
    Other,
}

struct Drawing {
    w: u32,
    h: u32,
    rgba: Vec<u8>,
    classes: Vec<u8>,
    truth: Vec<Drawn>,
    /// True iris ellipses, image-left eye first.
    irises: [Ellipse; 2],
}

/// Draws a face: an elliptical skin region (class 1) on a background (class 255), two eyes (`open`:
/// sclera, iris with pupil and highlight, an upper lash line over the iris top; closed: the lash line
/// only), brows, a mouth, and optionally hair (class 0) over the eye band.
fn draw(w: u32, h: u32, eye: EyeSpec, open: bool, hair: bool) -> Drawing {
    let n = (w * h) as usize;
    let mut rgba = vec![0u8; 4 * n];
    let mut classes = vec![255u8; n];
    let mut truth = vec![Drawn::Other; n];
    let cx = w as f32 / 2.0;
    let mirror = |x: f32| 2.0 * cx - x;
    for j in 0..h {
        for i in 0..w {
            let p = (j * w + i) as usize;
            let (x, y) = (i as f32 + 0.5, j as f32 + 0.5);
            let face = ((x - cx) / (0.45 * w as f32)).powi(2)
                + ((y - 0.5 * h as f32) / (0.48 * h as f32)).powi(2)
                < 1.0;
            if !face {
                continue;
            }
            let mut c = SKIN;
            let mut t = Drawn::Skin;
            classes[p] = 1;
            // Fold onto the image-left eye.
            let xf = if x > cx { mirror(x) } else { x };
            let (u, v) = (xf - eye.centre[0], y - eye.centre[1]);
            let r = ((u / eye.opening[0]).powi(2) + (v / eye.opening[1]).powi(2)).sqrt();
            let lash = v <= -0.2 * eye.opening[1] && r >= eye.lash_r0 && r <= 1.15;
            let closed_lash =
                !open && v.abs() <= 0.12 * eye.opening[1] + 1.0 && u.abs() <= eye.opening[0];
            if (open && lash) || closed_lash {
                c = LASH;
                t = Drawn::Lash;
            } else if open && r < 1.0 {
                let (iu, iv) = (u - eye.iris_off[0], v - eye.iris_off[1]);
                let ir = ((iu / eye.iris[0]).powi(2) + (iv / eye.iris[1]).powi(2)).sqrt();
                let hl = ((iu + 0.3 * eye.iris[0]).powi(2) + (iv + 0.4 * eye.iris[1]).powi(2))
                    .sqrt()
                    < 0.22 * eye.iris[0];
                if ir < 1.0 {
                    t = Drawn::Iris;
                    c = if hl {
                        [255, 255, 255]
                    } else if ir < 0.42 {
                        PUPIL
                    } else {
                        eye.iris_rgb
                    };
                } else {
                    c = SCLERA;
                    t = Drawn::Sclera;
                }
            } else {
                // Brows: a thick line above each eye; mouth: a small disc.
                let bv = v + 2.0 * eye.opening[1];
                if bv.abs() < 1.5 && u.abs() < 0.9 * eye.opening[0] {
                    c = BROW;
                    t = Drawn::Other;
                }
                if ((x - cx).powi(2) + (y - 0.8 * h as f32).powi(2)).sqrt() < 0.03 * w as f32 {
                    c = [200, 90, 100];
                    t = Drawn::Other;
                }
            }
            if hair && (y - eye.centre[1]).abs() < 2.5 * eye.opening[1] {
                c = HAIR;
                t = Drawn::Other;
                classes[p] = 0;
            }
            rgba[4 * p..4 * p + 3].copy_from_slice(&c);
            rgba[4 * p + 3] = 255;
            truth[p] = t;
        }
    }
    let left = Ellipse {
        centre: [
            eye.centre[0] + eye.iris_off[0],
            eye.centre[1] + eye.iris_off[1],
        ],
        semi_axes: eye.iris,
    };
    let right = Ellipse {
        centre: [mirror(left.centre[0]), left.centre[1]],
        semi_axes: eye.iris,
    };
    Drawing {
        w,
        h,
        rgba,
        classes,
        truth,
        irises: [left, right],
    }
}

fn run(d: &Drawing) -> FaceOutcome {
    decompose(&FaceInput {
        width: d.w,
        height: d.h,
        rgba: &d.rgba,
        classes: Some(&d.classes),
        projection: None,
    })
    .unwrap()
}

fn layers(o: FaceOutcome) -> Box<FaceLayers> {
    match o {
        FaceOutcome::Layers(l) => l,
        FaceOutcome::Unavailable(r, m) => panic!("unavailable: {r:?}: {m}"),
    }
}

/// IoU of two ellipses rastered at pixel centres over a `w x h` grid.
fn ellipse_iou(a: &Ellipse, b: &Ellipse, w: u32, h: u32) -> f32 {
    let (mut inter, mut uni) = (0u32, 0u32);
    for y in 0..h as usize {
        for x in 0..w as usize {
            let (ia, ib) = (a.contains(x, y), b.contains(x, y));
            inter += (ia && ib) as u32;
            uni += (ia || ib) as u32;
        }
    }
    inter as f32 / uni.max(1) as f32
}

/// Checks a decomposition's irises against the truth; returns the worst IoU and centre error.
fn check_irises(l: &FaceLayers, truth: &[Ellipse; 2], label: &str) -> (f32, f32) {
    assert_eq!(l.gaze.eyes.len(), 2, "{label}");
    let (mut worst_iou, mut worst_c) = (1.0f32, 0.0f32);
    for (e, t) in l.gaze.eyes.iter().zip(truth) {
        let fit = Ellipse {
            centre: e.iris_centre_px,
            semi_axes: e.iris_semi_axes_px,
        };
        let iou = ellipse_iou(&fit, t, l.width, l.height);
        let dc =
            ((fit.centre[0] - t.centre[0]).powi(2) + (fit.centre[1] - t.centre[1]).powi(2)).sqrt();
        println!("{label}: iris fit {fit:?} truth {t:?}: IoU {iou:.3}, centre error {dc:.3} px");
        assert!(iou >= MIN_IOU, "{label}: IoU {iou} < {MIN_IOU}");
        assert!(dc <= MAX_CENTRE_PX, "{label}: centre off by {dc} px");
        worst_iou = worst_iou.min(iou);
        worst_c = worst_c.max(dc);
    }
    (worst_iou, worst_c)
}

/// No pixel of base_skin inside the eye openings is iris-coloured; returns the smallest distance seen.
fn check_clean_whites(l: &FaceLayers, iris_rgb: [u8; 3], label: &str) -> f32 {
    let iris_lab = srgb8_to_lab(iris_rgb);
    let mut min_de = f32::INFINITY;
    for p in 0..(l.width * l.height) as usize {
        if l.eye_mask[p] == 0 {
            continue;
        }
        let c = [
            l.base_skin[4 * p],
            l.base_skin[4 * p + 1],
            l.base_skin[4 * p + 2],
        ];
        min_de = min_de.min(delta_e(srgb8_to_lab(c), iris_lab));
    }
    assert!(
        min_de > IRIS_COLOUR_DE,
        "{label}: an iris-coloured pixel (ΔE {min_de}) is left in base_skin"
    );
    min_de
}

/// At the reported travel in each direction no visible iris pixel leaves the eye-opening mask, and one
/// pixel further some does (or the image border stops it).
fn check_travel(l: &FaceLayers, label: &str) {
    let (w, h) = (l.width as i64, l.height as i64);
    let inside = |x: i64, y: i64| {
        x >= 0 && y >= 0 && x < w && y < h && l.eye_mask[(y * w + x) as usize] != 0
    };
    for e in &l.gaze.eyes {
        // This eye's visible iris: iris-layer pixels in the mask on this eye's half of the image.
        let right = e.image_right;
        let pts: Vec<(i64, i64)> = (0..w * h)
            .filter(|&p| {
                let x = p % w;
                l.iris[4 * p as usize + 3] != 0
                    && l.eye_mask[p as usize] != 0
                    && ((x >= w / 2) == right)
            })
            .map(|p| (p % w, p / w))
            .collect();
        assert!(!pts.is_empty(), "{label}: no visible iris");
        let t = e.travel_px;
        for (d, (dx, dy)) in [
            (t.left, (-1i64, 0i64)),
            (t.right, (1, 0)),
            (t.up, (0, -1)),
            (t.down, (0, 1)),
        ] {
            let d = d as i64;
            assert!(
                pts.iter().all(|&(x, y)| inside(x + dx * d, y + dy * d)),
                "{label}: iris leaves the eye opening at the largest offset {d} in ({dx}, {dy})"
            );
            let further = pts
                .iter()
                .all(|&(x, y)| inside(x + dx * (d + 1), y + dy * (d + 1)));
            assert!(
                !further,
                "{label}: offset {d} in ({dx}, {dy}) is not the largest"
            );
        }
        assert!(
            t.left + t.right >= 2 && t.up + t.down >= 1,
            "{label}: no room to move: {t:?}"
        );
        // The range maps saturate at exactly the travel.
        let o = e.gaze_offset(90.0, 0.0);
        assert!(
            (o[0] - t.right as f32 / l.width as f32).abs() < 1e-6,
            "{label}: {o:?} vs {t:?}"
        );
        let o = e.gaze_offset(0.0, -90.0);
        assert!(
            (o[1] - t.down as f32 / l.height as f32).abs() < 1e-6,
            "{label}: {o:?} vs {t:?}"
        );
    }
}

fn spec(iris_rgb: [u8; 3], scale: f32, iris_scale: f32) -> EyeSpec {
    EyeSpec {
        centre: [80.0, 110.0],
        opening: [22.0 * scale, 15.0 * scale],
        iris_off: [0.7, 0.5 * scale],
        iris: [9.5 * scale * iris_scale, 13.0 * scale * iris_scale],
        iris_rgb,
        lash_r0: 0.7,
    }
}

#[test]
fn face_layers_of_procedural_anime_eyes() {
    let cases = [
        ([60u8, 110, 220], 1.0, 1.0),
        ([60, 160, 80], 0.8, 1.05),
        ([150, 80, 30], 1.15, 0.9),
        ([200, 40, 50], 0.9, 1.1),
        ([140, 70, 200], 1.05, 0.95),
    ];
    let (mut worst_iou, mut worst_c, mut worst_de) = (1.0f32, 0.0f32, f32::INFINITY);
    for (k, &(rgb, s, is)) in cases.iter().enumerate() {
        let e = spec(rgb, s, is);
        let d = draw(251, 239, e, true, false);
        // The lash line covers part of the iris top (the case the fit must see through).
        let covered = (0..d.truth.len())
            .filter(|&p| d.truth[p] == Drawn::Lash && d.irises[0].contains(p % 251, p / 251))
            .count();
        assert!(
            covered > 0,
            "case {k}: the lash line does not cover the iris"
        );
        let l = layers(run(&d));
        let label = format!("case {k} iris {rgb:?} scale {s} iris scale {is}");
        let (iou, c) = check_irises(&l, &d.irises, &label);
        worst_iou = worst_iou.min(iou);
        worst_c = worst_c.max(c);
        worst_de = worst_de.min(check_clean_whites(&l, rgb, &label));
        check_travel(&l, &label);
        // The iris layer fills what the lash line hides of the fitted ellipse (all of it) and so of the true
        // iris (at least 80%: the fit and the truth differ along the rim).
        let fits: Vec<Ellipse> = l
            .gaze
            .eyes
            .iter()
            .map(|e| Ellipse {
                centre: e.iris_centre_px,
                semi_axes: e.iris_semi_axes_px,
            })
            .collect();
        for (irises, share) in [(&fits[..], 1.0f32), (&d.irises[..], 0.8)] {
            let hidden: Vec<usize> = (0..d.truth.len())
                .filter(|&p| {
                    d.truth[p] == Drawn::Lash && irises.iter().any(|e| e.contains(p % 251, p / 251))
                })
                .collect();
            let filled = hidden.iter().filter(|&&p| l.iris[4 * p + 3] == 255).count();
            assert!(
                filled as f32 >= share * hidden.len() as f32 && !hidden.is_empty(),
                "{label}: the iris layer fills {filled} of {} hidden iris pixels",
                hidden.len()
            );
        }
        // brow_lash holds every lash pixel; the eye mask holds every sclera and iris pixel.
        for p in 0..d.truth.len() {
            match d.truth[p] {
                Drawn::Lash => assert_eq!(
                    l.brow_lash[4 * p + 3],
                    255,
                    "{label}: lash pixel {p} missing"
                ),
                Drawn::Sclera | Drawn::Iris => {
                    assert_eq!(l.eye_mask[p], 255, "{label}: eye pixel {p} not in the mask")
                }
                Drawn::Skin => {
                    assert_eq!(l.eye_mask[p], 0, "{label}: skin pixel {p} in the eye mask")
                }
                Drawn::Other => {}
            }
        }
    }
    println!("procedural: worst IoU {worst_iou:.3}, worst centre error {worst_c:.3} px, min ΔE to iris in the whites {worst_de:.1}");
}

/// Without a class map the face is the largest region of the commonest opaque colour (a face crop).
#[test]
fn face_layers_without_a_class_map() {
    let e = spec([150, 80, 30], 1.0, 1.0);
    let d = draw(251, 239, e, true, false);
    let l = layers(
        decompose(&FaceInput {
            width: d.w,
            height: d.h,
            rgba: &d.rgba,
            classes: None,
            projection: None,
        })
        .unwrap(),
    );
    check_irises(&l, &d.irises, "no class map");
    check_clean_whites(&l, e.iris_rgb, "no class map");
    check_travel(&l, "no class map");
}

#[test]
fn face_layers_closed_and_hidden_eyes_are_unavailable() {
    let e = spec([60, 110, 220], 1.0, 1.0);
    match run(&draw(251, 239, e, false, false)) {
        FaceOutcome::Unavailable(Unavailable::EyesClosed, m) => println!("closed: {m}"),
        FaceOutcome::Unavailable(r, m) => panic!("closed eyes reported as {r:?}: {m}"),
        FaceOutcome::Layers(_) => panic!("closed eyes gave layers"),
    }
    match run(&draw(251, 239, e, true, true)) {
        FaceOutcome::Unavailable(Unavailable::EyesHidden, m) => println!("hidden: {m}"),
        FaceOutcome::Unavailable(r, m) => panic!("hidden eyes reported as {r:?}: {m}"),
        FaceOutcome::Layers(_) => panic!("hidden eyes gave layers"),
    }
    // No face skin at all.
    let mut d = draw(64, 64, e, true, false);
    d.classes.iter_mut().for_each(|c| *c = 3);
    assert!(matches!(
        run(&d),
        FaceOutcome::Unavailable(Unavailable::NoFace, _)
    ));
}

#[test]
fn face_layers_of_the_reference_character() {
    let c = ReferenceCharacter::new();
    let size = 256;
    let cam = reference_face_camera(size).unwrap();
    let r = render(&c, &cam, &TraceOptions::default()).unwrap();
    let m = cam.pixel_to_model();
    let l = layers(
        decompose(&FaceInput {
            width: size,
            height: size,
            rgba: &r.rgba,
            classes: Some(&r.classes),
            projection: Some((m, &r.depth)),
        })
        .unwrap(),
    );
    // Truth ellipses: the painted iris projected through the camera (image-left eye is the y < 0 one).
    let p = c.params;
    let mut truth = Vec::new();
    for sign in [-1.0f32, 1.0] {
        let y = sign * (p.eye_c[0] + p.iris_c[0]);
        let z = p.eye_c[1] + p.iris_c[1];
        let (px, _) = cam.project([0.1, y, z]);
        truth.push(Ellipse {
            centre: px,
            semi_axes: [p.iris_ab[0] / cam.pixel_size, p.iris_ab[1] / cam.pixel_size],
        });
    }
    let (iou, dc) = check_irises(&l, &[truth[0], truth[1]], "reference");
    // Visible iris pixels (iris layer inside the mask) against face_part at the hit points.
    let (mut inter, mut uni) = (0u32, 0u32);
    for j in 0..size {
        for i in 0..size {
            let q = (j * size + i) as usize;
            let truth_iris = r.hit_point(i, j).is_some_and(|h| {
                matches!(
                    c.face_part(h),
                    FacePart::Iris | FacePart::Pupil | FacePart::Highlight
                )
            });
            let got = l.iris[4 * q + 3] != 0 && l.eye_mask[q] != 0;
            inter += (truth_iris && got) as u32;
            uni += (truth_iris || got) as u32;
        }
    }
    let vis_iou = inter as f32 / uni as f32;
    println!("reference: visible iris IoU against face_part {vis_iou:.3} ({inter}/{uni})");
    assert!(vis_iou >= MIN_IOU, "visible iris IoU {vis_iou}");
    let iris_srgb = p.iris_rgb.map(stdgen::field::render::linear_to_srgb8);
    let de = check_clean_whites(&l, iris_srgb, "reference");
    check_travel(&l, "reference");
    // The 3D eye centres lie on the painted eyes.
    for (e, sign) in l.gaze.eyes.iter().zip([-1.0f32, 1.0]) {
        let m = e.eye_centre_model.expect("3D eye centre");
        assert!(
            (m[1] - sign * p.eye_c[0]).abs() < 0.004 && (m[2] - p.eye_c[1]).abs() < 0.006,
            "{m:?}"
        );
    }
    println!(
        "reference: IoU {iou:.3}, centre error {dc:.3} px, min ΔE to iris in the whites {de:.1}"
    );
}

#[test]
fn face_layers_bad_input_is_named() {
    let e = spec([60, 110, 220], 1.0, 1.0);
    let d = draw(65, 63, e, true, false);
    let err = |input: FaceInput<'_>| decompose(&input).unwrap_err().to_string();
    let m = err(FaceInput {
        width: 0,
        height: 0,
        rgba: &[],
        classes: None,
        projection: None,
    });
    assert!(m.contains("0x0"), "{m}");
    let m = err(FaceInput {
        width: 65,
        height: 63,
        rgba: &d.rgba,
        classes: Some(&d.classes[..100]),
        projection: None,
    });
    assert!(m.contains("class map") && m.contains("100"), "{m}");
    let m = err(FaceInput {
        width: 64,
        height: 63,
        rgba: &d.rgba,
        classes: None,
        projection: None,
    });
    assert!(
        m.contains(&(65 * 63 * 4).to_string()) && m.contains("64x63"),
        "{m}"
    );
}

fn write_png(path: &std::path::Path, w: u32, h: u32, px: &[u8], rgba: bool) {
    let bytes = if rgba {
        stdgen::face::files::png_rgba8(w, h, px).unwrap()
    } else {
        stdgen::face::files::png_l8(w, h, px).unwrap()
    };
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn face_layers_cli() {
    let exe = env!("CARGO_BIN_EXE_stdgen");
    let dir = std::env::temp_dir().join(format!("stdgen_face_cli_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let e = spec([60, 160, 80], 1.0, 1.0);
    // Open eyes from files: every layer written, gaze.json available.
    let d = draw(251, 239, e, true, false);
    write_png(&dir.join("front.png"), 251, 239, &d.rgba, true);
    write_png(&dir.join("classes.png"), 251, 239, &d.classes, false);
    let out = dir.join("open");
    let o = std::process::Command::new(exe)
        .args(["face", "--image"])
        .arg(dir.join("front.png"))
        .arg("--classes")
        .arg(dir.join("classes.png"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "base_skin.png",
        "iris.png",
        "brow_lash.png",
        "eye_mask.png",
        "gaze.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("gaze.json")).unwrap()).unwrap();
    assert_eq!(g["available"], true);
    assert_eq!(g["eyes"].as_array().unwrap().len(), 2);
    // Closed eyes: a clear error, non-zero exit, nothing written.
    let d = draw(251, 239, e, false, false);
    write_png(&dir.join("closed.png"), 251, 239, &d.rgba, true);
    write_png(&dir.join("closed_classes.png"), 251, 239, &d.classes, false);
    let out = dir.join("closed");
    let o = std::process::Command::new(exe)
        .args(["face", "--image"])
        .arg(dir.join("closed.png"))
        .arg("--classes")
        .arg(dir.join("closed_classes.png"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("no eyes found: EyesClosed"),
        "{err}"
    );
    assert!(!out.exists(), "wrote output for closed eyes");
    // A class map of the wrong size is named.
    let o = std::process::Command::new(exe)
        .args(["face", "--image"])
        .arg(dir.join("front.png"))
        .arg("--classes")
        .arg(dir.join("nope.png"))
        .arg("--out")
        .arg(dir.join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("nope.png"));
    write_png(&dir.join("small.png"), 10, 10, &[1u8; 100], false);
    let o = std::process::Command::new(exe)
        .args(["face", "--image"])
        .arg(dir.join("front.png"))
        .arg("--classes")
        .arg(dir.join("small.png"))
        .arg("--out")
        .arg(dir.join("x"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("10x10") && err.contains("251x239"),
        "{err}"
    );
    // The reference character end to end.
    let out = dir.join("reference");
    let o = std::process::Command::new(exe)
        .args(["face", "--reference", "--size", "129", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "base_skin.png",
        "iris.png",
        "brow_lash.png",
        "eye_mask.png",
        "gaze.json",
        "front.png",
        "classes.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
