//! Properties of the analytic reference character on the CPU: distance quality, layer semantics,
//! garment and hair geometry, and the ground-truth surface samples.

use stdgen::field::reference::{ReferenceCharacter, SplitMix64};
use stdgen::field::FieldSample;
use stdgen::field::{GridSpec, Layer};

/// Voxel of the StdGEN++ 256-grid; "clearly outside" means more than two of these away.
const FINE_VOXEL: f32 = 0.0055;

fn box_points(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = SplitMix64(seed);
    (0..n)
        .map(|_| {
            [
                rng.next_f32() * 1.4 - 0.7,
                rng.next_f32() * 1.4 - 0.7,
                rng.next_f32() * 2.1 - 1.05,
            ]
        })
        .collect()
}

/// Points near every part's surface: surface samples jittered by up to `jitter` per axis.
fn near_surface_points(
    c: &ReferenceCharacter,
    per_layer: usize,
    jitter: f32,
    seed: u64,
) -> Vec<[f32; 3]> {
    let mut rng = SplitMix64(seed);
    let mut out = Vec::new();
    for layer in [Layer::Body, Layer::Cloth, Layer::Hair] {
        for p in c.sample_surface(layer, per_layer, seed + layer.level() as u64) {
            out.push([
                p[0] + (rng.next_f32() * 2.0 - 1.0) * jitter,
                p[1] + (rng.next_f32() * 2.0 - 1.0) * jitter,
                p[2] + (rng.next_f32() * 2.0 - 1.0) * jitter,
            ]);
        }
    }
    out
}

/// `f_P = max(f, max_{s not in P} p_s - max_{s in P} p_s)`; for the whole character (P = all) just `f`.
fn layer_field(layer: Layer, s: &FieldSample) -> f32 {
    let mut kept = f32::NEG_INFINITY;
    let mut dropped = f32::NEG_INFINITY;
    for (class, &p) in s.semantics.iter().enumerate() {
        if layer.keeps(class) {
            kept = kept.max(p);
        } else {
            dropped = dropped.max(p);
        }
    }
    if dropped == f32::NEG_INFINITY {
        s.sdf
    } else {
        s.sdf.max(dropped - kept)
    }
}

/// A scalar function of a model-frame point.
type ScalarField<'a> = dyn Fn([f32; 3]) -> f32 + 'a;

fn grad_norm(f: &dyn Fn([f32; 3]) -> f32, p: [f32; 3]) -> f32 {
    const H: f32 = 5e-4;
    let mut g2 = 0.0f32;
    for a in 0..3 {
        let (mut lo, mut hi) = (p, p);
        lo[a] -= H;
        hi[a] += H;
        let g = (f(hi) - f(lo)) / (2.0 * H);
        g2 += g * g;
    }
    g2.sqrt()
}

#[test]
fn part_sdfs_are_1_lipschitz() {
    let c = ReferenceCharacter::new();
    let mut pts = box_points(20_000, 11);
    pts.extend(near_surface_points(&c, 4000, 0.05, 12));
    let parts: [(&str, Box<ScalarField>); 4] = [
        ("body", Box::new(|p| c.parts(p).body)),
        ("cloth", Box::new(|p| c.parts(p).cloth)),
        ("hair", Box::new(|p| c.parts(p).hair)),
        ("holistic", Box::new(|p| c.eval_sample(p).sdf)),
    ];
    let mut failures: Vec<String> = Vec::new();
    for (name, f) in parts.iter() {
        let mut g: Vec<f32> = pts.iter().map(|&p| grad_norm(f.as_ref(), p)).collect();
        g.sort_by(f32::total_cmp);
        let q = |x: f64| g[((g.len() - 1) as f64 * x) as usize];
        let in_band =
            g.iter().filter(|&&v| (0.9..=1.05).contains(&v)).count() as f64 / g.len() as f64;
        println!(
            "{name}: |grad| min {:.4} p1 {:.4} p5 {:.4} median {:.4} max {:.5}; in [0.9, 1.05]: {:.2}%",
            q(0.0),
            q(0.01),
            q(0.05),
            q(0.5),
            q(1.0),
            100.0 * in_band
        );
        // Never steeper than a distance (smooth-min, min, max and abs cannot raise the slope). Checked on
        // difference quotients along random directions: the norm of three axis quotients exceeds 1 at
        // creases (max(x, y) gives sqrt 2) even for a 1-Lipschitz function.
        let mut rng = SplitMix64(13);
        let mut worst = 0.0f32;
        for &p in &pts {
            let u = glam::Vec3::new(
                rng.next_f32() - 0.5,
                rng.next_f32() - 0.5,
                rng.next_f32() - 0.5,
            )
            .normalize_or(glam::Vec3::X);
            for h in [1e-3f32, 2e-2] {
                let q2 = (glam::Vec3::from_array(p) + u * h).to_array();
                worst = worst.max((f(q2) - f(p)).abs() / h);
            }
        }
        println!("{name}: max difference quotient {worst:.5}");
        if worst > 1.002 {
            failures.push(format!("{name}: difference quotient {worst}"));
        }
        // ... and a near-true distance except in the smooth-min fillets and at the boolean creases.
        if in_band < 0.94 {
            failures.push(format!("{name}: only {in_band} of |grad| in [0.9, 1.05]"));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

#[test]
fn layer_sdfs_have_the_exact_solids_as_zero_sets() {
    let c = ReferenceCharacter::new();
    let mut pts = box_points(30_000, 21);
    pts.extend(near_surface_points(&c, 5000, 0.03, 22));
    for layer in [
        Layer::Body,
        Layer::Cloth,
        Layer::Hair,
        Layer::Whole,
        Layer::NoHair,
    ] {
        let (mut n_in, mut n_out, mut bad) = (0, 0, Vec::new());
        for &p in &pts {
            let s = c.eval_sample(p);
            let f = layer_field(layer, &s);
            if c.inside(layer, p) {
                n_in += 1;
                if f >= 0.0 {
                    bad.push((p, f, "inside but f_P >= 0"));
                }
            } else if c.layer_sdf(layer, p) > 2.0 * FINE_VOXEL {
                n_out += 1;
                if f <= 0.0 {
                    bad.push((p, f, "outside but f_P <= 0"));
                }
            }
        }
        println!("{}: {n_in} inside, {n_out} clearly outside", layer.name());
        assert!(
            n_in > 2000,
            "{}: too few inside points ({n_in})",
            layer.name()
        );
        assert!(
            bad.is_empty(),
            "{}: {} failures, first {:?}",
            layer.name(),
            bad.len(),
            &bad[..bad.len().min(5)]
        );
    }
}

#[test]
fn cloth_shell_does_not_contain_the_body() {
    let c = ReferenceCharacter::new();
    let p = c.params;
    let mut pts = box_points(30_000, 31);
    pts.extend(near_surface_points(&c, 5000, 0.03, 32));
    let mut n_body = 0;
    for &q in &pts {
        let d = c.parts(q);
        if d.body < 0.0 {
            n_body += 1;
            // The body is in the hollow: no body point is shell material.
            assert!(
                d.cloth > 0.0,
                "body point {q:?} inside the cloth shell: {d:?}"
            );
        }
        if d.cloth < 0.0 {
            // The shell keeps at least its gap (less the fillet rounding of f32) from the body.
            assert!(
                d.body > 0.5 * p.top_gap,
                "shell point {q:?} touches the body: {d:?}"
            );
        }
    }
    assert!(n_body > 2000, "{n_body} body points");
}

#[test]
fn skirt_has_an_air_gap_to_the_thighs() {
    let c = ReferenceCharacter::new();
    // March outwards from the left thigh's axis at mid-skirt height: leg, then air, then the skirt.
    let z = -0.3;
    let mut phase = 0;
    let (mut air_from, mut air_to) = (0.0f32, 0.0f32);
    for i in 0..4000 {
        let y = 0.08 + i as f32 * 1e-4;
        let d = c.parts([0.0, y, z]);
        match phase {
            0 if d.body >= 0.0 => {
                phase = 1;
                air_from = y;
            }
            1 if d.cloth < 0.0 => {
                phase = 2;
                air_to = y;
                break;
            }
            1 => assert!(d.hair > 0.0 && d.body > 0.0, "not air at y={y}: {d:?}"),
            _ => {}
        }
    }
    assert_eq!(phase, 2, "no leg-air-skirt sequence found");
    println!(
        "air gap between thigh and skirt at z={z}: {:.4}",
        air_to - air_from
    );
    assert!(air_to - air_from > 0.05);
    // The whole hem ring stays clear of the legs.
    for k in 0..360 {
        let a = (k as f32).to_radians();
        let r = c.params.skirt_r1 - 0.5 * c.params.cloth_t;
        let d = c.parts([r * a.cos(), r * a.sin(), c.params.skirt_z1]);
        assert!(d.body > 0.05, "hem at {k} deg is {} from the body", d.body);
    }
}

#[test]
fn hair_does_not_overlap_the_cloth() {
    let c = ReferenceCharacter::new();
    let mut rng = SplitMix64(41);
    let mut pts: Vec<[f32; 3]> = (0..200_000)
        .map(|_| {
            [
                rng.next_f32() * 0.8 - 0.4,
                rng.next_f32() * 0.9 - 0.45,
                rng.next_f32() * 0.7 + 0.25,
            ]
        })
        .collect();
    pts.extend(near_surface_points(&c, 5000, 0.02, 42));
    for q in pts {
        let d = c.parts(q);
        assert!(
            !(d.hair < 0.0 && d.cloth < 0.0),
            "hair and cloth overlap at {q:?}: {d:?}"
        );
    }
    // And not by a whisker: the nearest the two get on sampled hair surface points.
    let min_gap = c
        .sample_surface(Layer::Hair, 20_000, 43)
        .into_iter()
        .map(|q| c.parts(q).cloth)
        .fold(f32::INFINITY, f32::min);
    println!("closest hair-surface point to the cloth: {min_gap:.4}");
    assert!(min_gap > 0.02);
}

/// Radius of the left side lock measured on the hair SDF: bisection along a normal of its midpoint.
fn side_lock_radius(c: &ReferenceCharacter) -> f32 {
    let p = c.params;
    let a = glam::Vec3::from_array(p.lock_a);
    let b = glam::Vec3::from_array(p.lock_b);
    let axis = (b - a).normalize();
    let n = axis.cross(glam::Vec3::X).normalize();
    let m = 0.5 * (a + b);
    let (mut lo, mut hi) = (0.0f32, 0.05f32);
    assert!(c.parts(m.to_array()).hair < 0.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if c.parts((m + n * mid).to_array()).hair < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    // Beyond the surface the strand stands alone: no other hair within 3 radii.
    for k in 1..30 {
        let t = hi + k as f32 * 1e-3;
        assert!(c.parts((m + n * t).to_array()).hair > 0.0);
    }
    lo
}

#[test]
fn thin_strand_is_between_the_128_and_100_grid_voxels() {
    let c = ReferenceCharacter::new();
    let r = side_lock_radius(&c);
    println!("side lock radius {r:.5} (param {})", c.params.thin_r);
    assert!((r - c.params.thin_r).abs() < 1e-5);
    // Below 0.014/sqrt(2): a 100-grid cross-section can miss it; above 0.011/sqrt(2): a 128-grid cannot.
    assert!(r < 0.0099 && r > 0.0078, "radius {r}");
}

/// For each lattice z-layer the free part of the left side lock crosses, whether some lattice vertex of
/// that layer lies inside the hair. Returns (layers crossed, layers with a hit).
fn side_lock_coverage(c: &ReferenceCharacter, grid: GridSpec) -> (usize, usize) {
    let p = c.params;
    let (a, b) = (p.lock_a, p.lock_b);
    let (mut crossed, mut hit) = (0, 0);
    for iz in 0..=grid.res[2] {
        let z = grid.axis_coord(2, iz);
        // Only the free part, well below the cap and above the tip's rounding.
        if z > 0.64 || z < b[2] + 0.02 {
            continue;
        }
        let t = (z - a[2]) / (b[2] - a[2]);
        let cx = a[0] + t * (b[0] - a[0]);
        let cy = a[1] + t * (b[1] - a[1]);
        crossed += 1;
        let mut any = false;
        for ix in 0..=grid.res[0] {
            let x = grid.axis_coord(0, ix);
            if (x - cx).abs() > 0.03 {
                continue;
            }
            for iy in 0..=grid.res[1] {
                let y = grid.axis_coord(1, iy);
                if (y - cy).abs() > 0.03 {
                    continue;
                }
                if c.parts([x, y, z]).hair < 0.0 {
                    any = true;
                }
            }
        }
        if any {
            hit += 1;
        }
    }
    (crossed, hit)
}

#[test]
fn thin_strand_is_broken_on_the_100_grid_and_whole_on_finer_grids() {
    let c = ReferenceCharacter::new();
    let coarse = side_lock_coverage(&c, GridSpec::stdgen([100, 100, 150]));
    let mid = side_lock_coverage(&c, GridSpec::stdgen([128, 128, 192]));
    let fine = side_lock_coverage(&c, GridSpec::stdgen([256, 256, 384]));
    println!(
        "side lock layers hit/crossed: 100-grid {coarse:?}, 128-grid {mid:?}, 256-grid {fine:?}"
    );
    assert!(
        coarse.1 < coarse.0,
        "the 100-grid resolves every layer: {coarse:?}"
    );
    assert_eq!(mid.1, mid.0);
    assert_eq!(fine.1, fine.0);
}

#[test]
fn surface_samples_lie_on_the_layer_surfaces() {
    let c = ReferenceCharacter::new();
    for layer in Layer::ALL {
        let s = c.sample_surface(layer, 3000, 51);
        assert_eq!(s.len(), 3000, "{}", layer.name());
        let worst = s
            .iter()
            .map(|&p| c.layer_sdf(layer, p).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "{}: |d| up to {worst}", layer.name());
        assert_eq!(s, c.sample_surface(layer, 3000, 51), "not deterministic");
    }
}

#[test]
fn figure_fits_the_box_with_anime_proportions() {
    let c = ReferenceCharacter::new();
    let s = c.sample_surface(Layer::Whole, 40_000, 61);
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &s {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    println!("whole-character bounds {lo:?} .. {hi:?}");
    assert!(lo[0] > -0.6 && hi[0] < 0.6 && lo[1] > -0.65 && hi[1] < 0.65);
    assert!(lo[2] > -0.95 && lo[2] < -0.9, "feet at {}", lo[2]);
    assert!(hi[2] > 0.85 && hi[2] < 0.95, "top at {}", hi[2]);
    // About six heads tall: the head (chin to crown) is a sixth of the height.
    let p = c.params;
    let head = p.head_c[2] + p.head_r - (p.chin_c[2] - p.chin_r);
    let ratio = (hi[2] - lo[2]) / head;
    assert!((5.5..6.5).contains(&ratio), "{ratio} heads tall");
}

/// The painted face: the exact part query agrees with the colour of every sample (each part has its own
/// colour), the eyes sit on face skin (class 1) and are mirror-symmetric, and every part appears.
#[test]
fn reference_character_face_parts_match_colours() {
    use stdgen::field::reference::FacePart;
    let c = ReferenceCharacter::new();
    let p = c.params;
    let parts = [
        FacePart::Skin,
        FacePart::Sclera,
        FacePart::Iris,
        FacePart::Pupil,
        FacePart::Highlight,
        FacePart::Lash,
        FacePart::Brow,
        FacePart::Mouth,
    ];
    let mut seen = std::collections::HashSet::new();
    // Points on the front of the face, on the body surface (projected along x from the front).
    let n = 160;
    for iy in 0..n {
        for iz in 0..n {
            let y = -0.1 + 0.2 * (iy as f32 + 0.5) / n as f32;
            let z = 0.5 + 0.2 * (iz as f32 + 0.5) / n as f32;
            // March from the front onto the head surface along -x.
            let mut x = 0.3f32;
            let mut hit = false;
            for _ in 0..200 {
                let d = c.eval_sample([x, y, z]).sdf;
                if d < 1e-5 {
                    hit = true;
                    break;
                }
                x -= d;
                if x < -0.3 {
                    break;
                }
            }
            if !hit {
                continue;
            }
            let q = [x - 1e-4, y, z];
            let s = c.eval_sample(q);
            let part = c.face_part(q);
            if part == FacePart::None {
                continue;
            }
            seen.insert(part);
            let want = p.part_rgb(part).to_array();
            assert_eq!(s.rgb, want, "{q:?}: {part:?}");
            assert!(s.semantics[1] > 0.5, "{q:?}: {part:?} is not face skin");
            // Mirror symmetry of the painting.
            assert_eq!(c.face_part([q[0], -q[1], q[2]]), part, "{q:?}");
        }
    }
    for part in parts {
        assert!(seen.contains(&part), "no {part:?} on the face");
    }
    // Distinct colours, so the colour field alone identifies each part.
    for (i, a) in parts.iter().enumerate() {
        for b in &parts[i + 1..] {
            assert_ne!(
                p.part_rgb(*a),
                p.part_rgb(*b),
                "{a:?} and {b:?} share a colour"
            );
        }
    }
}
