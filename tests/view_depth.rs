//! The GPU visibility rasteriser (`view_depth`: triangles into a pinhole view's depth buffer, atomicMin on
//! the depth bits) against its CPU reference (src/kernels/cpu/view_depth.rs) on odd sizes, and the CPU
//! reference against known depths (a plane facing the camera, a sphere's ray intersection).

mod support;

use stdgen::field::render::{PinholeCamera, INPUT_REACH};
use stdgen::kernels::cpu::view_depth::{rasterise, unpack};
use stdgen::kernels::view_depth::EMPTY;
use stdgen::mesh::{model_to_output, Mesh};
use stdgen::nn::cameras::INPUT_CAMERAS;
use stdgen::pipeline::backproject::{depth_buffers, NEAR};
use support::gpu::{with_gpu, Rng};

/// A UV sphere (model frame) of radius `r` at `c`: `rings` x `segs` quads as two triangles each.
fn sphere(c: [f32; 3], r: f32, rings: u32, segs: u32) -> (Vec<[f32; 3]>, Vec<u32>) {
    let mut v = Vec::new();
    for i in 0..=rings {
        let th = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..segs {
            let ph = 2.0 * std::f32::consts::PI * j as f32 / segs as f32;
            v.push([
                c[0] + r * th.sin() * ph.cos(),
                c[1] + r * th.sin() * ph.sin(),
                c[2] + r * th.cos(),
            ]);
        }
    }
    let mut t = Vec::new();
    for i in 0..rings {
        for j in 0..segs {
            let a = i * segs + j;
            let b = i * segs + (j + 1) % segs;
            let (c2, d) = (a + segs, b + segs);
            t.extend([a, b, d, a, d, c2]);
        }
    }
    (v, t)
}

/// The test scene (model frame), two meshes: a sphere at the origin; a smaller one in front of it (towards
/// view 0), 60 random triangles in the box, one triangle through the camera plane of view 0 (skipped: no
/// clipping) and a degenerate one.
fn scene() -> [(Vec<[f32; 3]>, Vec<u32>); 2] {
    let first = sphere([0.0, 0.0, 0.0], 0.5, 9, 13);
    let (mut v, mut t) = sphere([0.9, 0.2, 0.3], 0.2, 5, 7);
    let mut rng = Rng(7);
    for _ in 0..60 {
        let b = v.len() as u32;
        for _ in 0..3 {
            v.push([0, 1, 2].map(|_| rng.uniform(-0.8, 0.8)));
        }
        t.extend([b, b + 1, b + 2]);
    }
    let b = v.len() as u32;
    v.extend([[6.0, 0.0, 0.0], [3.0, 0.3, 0.0], [3.0, 0.0, 0.3]]);
    v.extend([[0.1, 0.1, 0.1]; 3]);
    t.extend([b, b + 1, b + 2, b + 3, b + 4, b + 5]);
    [first, (v, t)]
}

/// The meshes concatenated as the kernel sees them: model-frame positions with the mesh's index in w.
fn tagged(meshes: &[(Vec<[f32; 3]>, Vec<u32>)]) -> (Vec<[f32; 4]>, Vec<u32>) {
    let (mut v4, mut t4) = (Vec::new(), Vec::new());
    for (k, (v, t)) in meshes.iter().enumerate() {
        let base = v4.len() as u32;
        v4.extend(v.iter().map(|p| [p[0], p[1], p[2], k as f32]));
        t4.extend(t.iter().map(|i| i + base));
    }
    (v4, t4)
}

/// The scene as an output-frame mesh (what the bake hands `depth_buffers`).
fn mesh(v: &[[f32; 3]], t: &[u32]) -> Mesh {
    Mesh {
        positions: v.iter().map(|&p| model_to_output(p)).collect(),
        indices: t.to_vec(),
        ..Default::default()
    }
}

/// GPU against the CPU reference, per camera (view 1 at 37x29, view 0 at 1x1, view 4 at 41x41, view 3 at
/// 64x48), two meshes: coverage (finite or +inf) agrees on every pixel but at most 1% + 1 of them, and where
/// both cover a pixel the depths agree within 1e-5 relative and the mesh tags are equal, again on all but
/// 1% + 1 of the pixels (a pixel centre on a shared edge or a silhouette that float rounding tips to another
/// triangle). Ties: a pixel centre on an edge belongs to both triangles; the smallest depth wins (within 8
/// ulp the smaller tag), so the order the triangles run in does not matter. Both meshes are seen.
/// Measured on lavapipe: 0 coverage and 0 depth differences, largest relative difference 0 (bit-equal).
#[test]
fn view_depth_matches_cpu_reference_on_odd_sizes() {
    let sc = scene();
    let (v, t) = tagged(&sc);
    let meshes = [mesh(&sc[0].0, &sc[0].1), mesh(&sc[1].0, &sc[1].1)];
    let cams: Vec<PinholeCamera> = [(1, 37, 29), (0, 1, 1), (4, 41, 41), (3, 64, 48)]
        .iter()
        .map(|&(k, w, h)| {
            PinholeCamera::from_input_camera(&INPUT_CAMERAS[k], w, h, INPUT_REACH).unwrap()
        })
        .collect();
    with_gpu(|gpu| {
        let got = depth_buffers(gpu, &cams, &[&meshes[0], &meshes[1]]).unwrap();
        let mut tags = [0usize; 2];
        for (cam, g) in cams.iter().zip(&got) {
            let want = rasterise(&cam.depth_params(0, 0, NEAR), &v, &t);
            let n = want.len();
            assert_eq!(g.len(), n);
            let (mut cov, mut dd, mut covered, mut max_rel) = (0, 0, 0, 0f32);
            for q in 0..n {
                let ((a, ta), (b, tb)) = (unpack(g[q]), unpack(want[q]));
                assert!(!a.is_nan(), "pixel {q}: NaN depth");
                if a.is_finite() != b.is_finite() {
                    cov += 1;
                    continue;
                }
                if !a.is_finite() {
                    assert_eq!(a, f32::INFINITY);
                    continue;
                }
                covered += 1;
                tags[ta as usize] += 1;
                let rel = (a - b).abs() / b;
                max_rel = max_rel.max(rel);
                if rel > 1e-5 || ta != tb {
                    dd += 1;
                }
            }
            eprintln!(
                "view_depth {}x{}: {covered} covered, {cov} coverage and {dd} depth differences, \
                 largest relative difference {max_rel:e}",
                cam.width, cam.height
            );
            assert!(
                cov <= n / 100 + 1,
                "{}x{}: {cov} coverage differences",
                cam.width,
                cam.height
            );
            assert!(
                dd <= n / 100 + 1,
                "{}x{}: {dd} depth differences",
                cam.width,
                cam.height
            );
            // The sphere at the origin fills the middle of every view.
            assert!(
                covered * 4 > n,
                "{}x{}: only {covered} covered",
                cam.width,
                cam.height
            );
        }
        assert!(tags[0] > 0 && tags[1] > 0, "both meshes seen: {tags:?}");
    });
}

/// The CPU reference's depth is the distance along each pixel's ray: a square facing view 0 at camera
/// distance D gives D * |ray vector| (within 1e-5 relative) on every pixel it covers, which is every pixel
/// whose ray meets it; a finely tessellated sphere (96 x 128 quads, radius 0.5) gives the exact ray-sphere
/// distance within 2e-3 (its chord error over the cosine) where the ray passes within 0.4 of the centre;
/// the triangle through the camera plane and the degenerate one draw nothing.
#[test]
fn view_depth_cpu_reference_is_the_ray_distance() {
    let cam = PinholeCamera::from_input_camera(&INPUT_CAMERAS[0], 33, 27, INPUT_REACH).unwrap();
    let dist = (cam.position.iter().map(|x| x * x).sum::<f32>()).sqrt();
    // The square: in the plane through the origin perpendicular to the optical axis, 0.6 across.
    let c = [0, 1, 2].map(|k| cam.position[k] + dist * cam.forward[k]);
    let corner = |a: f32, b: f32| [0, 1, 2].map(|k| c[k] + a * cam.right[k] + b * cam.down[k]);
    let v = vec![
        corner(-0.3, -0.3),
        corner(0.3, -0.3),
        corner(0.3, 0.3),
        corner(-0.3, 0.3),
    ];
    let t = vec![0, 1, 2, 0, 2, 3];
    let (v, _) = tagged(&[(v, vec![])]);
    let depth = |v: &[[f32; 4]], t: &[u32]| -> Vec<f32> {
        rasterise(&cam.depth_params(0, 0, NEAR), v, t)
            .iter()
            .map(|&x| unpack(x).0)
            .collect()
    };
    let d = depth(&v, &t);
    let mut hits = 0;
    for j in 0..cam.height {
        for i in 0..cam.width {
            let (x, y) = (i as f32 + 0.5, j as f32 + 0.5);
            let a = (x - cam.principal[0]) / cam.focal[0];
            let b = (y - cam.principal[1]) / cam.focal[1];
            let inside = (a * dist).abs() < 0.3 - 1e-4 && (b * dist).abs() < 0.3 - 1e-4;
            let outside = (a * dist).abs() > 0.3 + 1e-4 || (b * dist).abs() > 0.3 + 1e-4;
            let q = (j * cam.width + i) as usize;
            if inside {
                hits += 1;
                let want = dist * (1.0 + a * a + b * b).sqrt();
                assert!(
                    (d[q] - want).abs() <= 1e-5 * want,
                    "pixel ({i}, {j}): {} vs {want}",
                    d[q]
                );
            } else if outside {
                assert!(
                    d[q].is_infinite(),
                    "pixel ({i}, {j}) outside the square: {}",
                    d[q]
                );
            }
        }
    }
    assert!(hits > 20, "{hits} pixels on the square");
    let (v, t) = tagged(&[sphere([0.0; 3], 0.5, 96, 128)]);
    let d = depth(&v, &t);
    let mut hits = 0;
    for j in 0..cam.height {
        for i in 0..cam.width {
            let r = cam.ray_dir(i as f32 + 0.5, j as f32 + 0.5);
            let o = cam.position;
            let bq = o.iter().zip(&r).map(|(a, b)| a * b).sum::<f32>();
            let cq = o.iter().map(|a| a * a).sum::<f32>() - 0.25;
            let disc = bq * bq - cq;
            let q = (j * cam.width + i) as usize;
            if disc > 0.09 {
                hits += 1;
                let want = -bq - disc.sqrt();
                assert!(
                    (d[q] - want).abs() <= 2e-3,
                    "sphere pixel ({i}, {j}): {} vs {want}",
                    d[q]
                );
            }
        }
    }
    assert!(hits > 50, "{hits} pixels on the sphere");
    let (v, t) = tagged(&scene()[1..]);
    let d = rasterise(&cam.depth_params(0, 0, NEAR), &v, &t[t.len() - 6..]);
    assert!(d.iter().all(|&x| x == EMPTY), "a skipped triangle drew");
}
