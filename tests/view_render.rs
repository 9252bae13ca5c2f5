//! The GPU six-view renderer (`view_render`: sphere tracing of the analytic reference character through a
//! pinhole camera) against its CPU reference (src/kernels/cpu/view_render.rs) on odd sizes, the CPU
//! reference against the generic CPU renderer (src/field/render.rs), and `stdgen render-views`.
// Test loops index several arrays by pixel, as the kernel does.
#![allow(clippy::needless_range_loop)]

mod support;

use stdgen::field::reference::ReferenceCharacter;
use stdgen::field::render::{self, PinholeCamera, TraceOptions, BACKGROUND, INPUT_REACH};
use stdgen::kernels::cpu::reference_character::ReferenceParams;
use stdgen::kernels::cpu::view_render::{self as cpu_view, Pixel, MISS_CLASS};
use stdgen::nn::cameras::INPUT_CAMERAS;
use support::gpu::with_gpu;

/// The cameras of the test: view 1 (azimuth 45) squeezed to 37x29 (odd, not square), view 0 at 1x1 (its
/// one ray goes through the origin, into the chest), view 4 (azimuth 270) at 41x41.
fn cameras() -> Vec<PinholeCamera> {
    vec![
        PinholeCamera::from_input_camera(&INPUT_CAMERAS[1], 37, 29, 1.6).unwrap(),
        input_view(0, 1),
        input_view(4, 41),
    ]
}

/// GPU against the CPU reference, per camera: hit/miss (the silhouette) differs on at most 1% of the
/// pixels plus one, and only on pixels whose CPU ray passes within 2e-3 of the surface
/// (a grazing ray that float32 rounding can tip either way); on common hits the class agrees on at least
/// 99% (the rest sit on a part boundary), the depth within 1e-3 and, where the class agrees, each colour
/// byte within 2 (pow/rounding in sRGB encoding). Measured on lavapipe: 0 silhouette and 0 class
/// differences, depth within 3e-6, colour within 0 bytes.
#[test]
fn view_render_matches_cpu_reference_on_odd_sizes() {
    let params = ReferenceParams::default();
    let opts = TraceOptions::default();
    with_gpu(|gpu| {
        for cam in cameras() {
            let (w, h) = (cam.width, cam.height);
            let g = render::render_reference_gpu(gpu, &cam, &opts).unwrap();
            let kp = cam.view_params(&opts);
            let c: Vec<Pixel> = cpu_view::render(&params, &kp, h);
            let n = (w * h) as usize;
            let (mut sil, mut cls, mut hits) = (0, 0, 0);
            let (mut max_dd, mut max_dc) = (0.0f32, 0u8);
            for q in 0..n {
                let gh = g.classes[q] != BACKGROUND;
                let ch = c[q].class != MISS_CLASS;
                if gh != ch {
                    sil += 1;
                    // The CPU ray's closest approach to the surface (its smallest sdf) is tiny.
                    let (o, d) = (
                        cam.position,
                        cam.ray_dir((q as u32 % w) as f32 + 0.5, (q as u32 / w) as f32 + 0.5),
                    );
                    let mut best = f32::INFINITY;
                    let mut t = 0.0;
                    while t < cam.max_depth {
                        let p = [0, 1, 2].map(|k| o[k] + t * d[k]);
                        best = best.min(params.eval_sample(p).sdf.abs());
                        t += 5e-4;
                    }
                    assert!(
                        best < 2e-3,
                        "{w}x{h} pixel {q}: silhouette differs {best} from the surface"
                    );
                    continue;
                }
                if !gh {
                    assert_eq!(
                        &g.rgba[4 * q..4 * q + 4],
                        &[255, 255, 255, 0],
                        "{w}x{h} pixel {q}: background"
                    );
                    assert!(g.depth[q].is_infinite());
                    continue;
                }
                hits += 1;
                max_dd = max_dd.max((g.depth[q] - c[q].depth).abs());
                if u32::from(g.classes[q]) != c[q].class {
                    cls += 1;
                    continue;
                }
                let cb = c[q].bytes();
                for k in 0..4 {
                    max_dc = max_dc.max(g.rgba[4 * q + k].abs_diff(cb[k]));
                }
            }
            eprintln!(
                "view_render {w}x{h}: {hits} common hits, {sil} silhouette and {cls} class differences, \
                 depth within {max_dd:e}, colour within {max_dc}"
            );
            assert!(sil <= n / 100 + 1, "{w}x{h}: {sil} silhouette differences");
            assert!(
                cls * 100 <= hits,
                "{w}x{h}: {cls} class differences of {hits}"
            );
            assert!(max_dd <= 1e-3, "{w}x{h}: depth differs by {max_dd}");
            assert!(max_dc <= 2, "{w}x{h}: colour differs by {max_dc}");
            assert!(n == 1 || hits * 20 > n, "{w}x{h}: only {hits} hits");
            if n == 1 {
                assert_eq!(
                    hits, 1,
                    "the 1x1 front view's ray through the origin hits the chest"
                );
            }
        }
    });
}

/// The CPU reference is the generic renderer's pinhole path on this field, step for step: the same hits,
/// depths, classes and colours (bit for bit), the generic renderer leaving misses transparent black.
#[test]
fn view_render_cpu_reference_equals_the_field_renderer() {
    let params = ReferenceParams::default();
    let opts = TraceOptions::default();
    for cam in cameras() {
        let r = render::render(&ReferenceCharacter::new(), &cam, &opts).unwrap();
        let c = cpu_view::render(&params, &cam.view_params(&opts), cam.height);
        for (q, p) in c.iter().enumerate() {
            if p.class == MISS_CLASS {
                assert_eq!(r.classes[q], BACKGROUND, "pixel {q}");
                continue;
            }
            assert_eq!(u32::from(r.classes[q]), p.class, "pixel {q}");
            assert_eq!(r.depth[q].to_bits(), p.depth.to_bits(), "pixel {q}");
            assert_eq!(&r.rgba[4 * q..4 * q + 4], &p.bytes(), "pixel {q}");
        }
    }
}

/// `stdgen render-views --out DIR --size 24` writes the six views (white background) and their class
/// maps; the folder is a valid `--views` input; a bad size is refused by name.
#[test]
fn view_render_cli_writes_six_views() {
    let dir = std::env::temp_dir().join(format!("stdgen-render-views-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(["render-views", "--size", "24", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let paths = stdgen::pipeline::view_paths(std::slice::from_ref(&dir)).unwrap();
    let views = stdgen::pipeline::read_views(&paths, 24).unwrap();
    assert_eq!(views.len(), 6 * 3 * 24 * 24);
    for v in 0..6 {
        let img = stdgen::face::files::read_rgba8(&dir.join(format!("{v}.png"))).unwrap();
        assert_eq!((img.width, img.height), (24, 24));
        // Corners are background (white); the centre column holds the figure.
        assert_eq!(&img.pixels[0..4], &[255, 255, 255, 0], "view {v}");
        let hits = img.pixels.chunks(4).filter(|p| p[3] == 255).count();
        assert!(hits > 30, "view {v}: {hits} figure pixels");
        let (cw, ch, cls) =
            stdgen::face::files::read_classes(&dir.join(format!("classes_{v}.png"))).unwrap();
        assert_eq!((cw, ch), (24, 24));
        assert_eq!(cls.iter().filter(|&&c| c != 255).count(), hits, "view {v}");
    }
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_stdgen"))
        .args(["render-views", "--size", "0", "--out"])
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("0x0"), "{err}");
    assert!(!dir.join("bad").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Input view `v` of the model at `size` x `size` pixels.
fn input_view(v: usize, size: u32) -> PinholeCamera {
    PinholeCamera::from_input_camera(&INPUT_CAMERAS[v], size, size, INPUT_REACH).unwrap()
}
