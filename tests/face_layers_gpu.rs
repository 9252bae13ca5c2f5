//! The painted face of the `reference_character` kernel on the GPU (lavapipe, validation on) against its
//! CPU reference at points on the front of the face, where the random points of `tests/character_gpu.rs`
//! seldom land: the colours must agree except within 1e-4 of a part boundary, where f32 rounding of
//! `length` may decide differently.

mod support;

use stdgen::field::reference::ReferenceCharacter;
use stdgen::field::render::{reference_face_camera, render, TraceOptions};
use stdgen::field::{Field, FieldSample};
use support::gpu::with_gpu;

#[test]
fn reference_character_face_colours_match_cpu_on_gpu() {
    with_gpu(|gpu| {
        let c = ReferenceCharacter::new();
        // The hit points of a 121x121 front render of the face (an odd count).
        let cam = reference_face_camera(121).unwrap();
        let r = render(&c, &cam, &TraceOptions::default()).unwrap();
        let pts: Vec<[f32; 3]> = (0..121u32)
            .flat_map(|j| (0..121u32).map(move |i| (i, j)))
            .filter_map(|(i, j)| r.hit_point(i, j))
            .collect();
        let n = pts.len();
        let p4: Vec<[f32; 4]> = pts.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
        let points = gpu.buffer_from("points", &p4).unwrap();
        let out = gpu.buffer("samples", n as u64 * 48).unwrap();
        let dev = c.device(gpu).unwrap();
        let mut rec = gpu.record("face colours");
        dev.record_points(&mut rec, points.all(), out.all(), n as u32)
            .unwrap();
        rec.submit().unwrap();
        let got: Vec<FieldSample> = out.read(0, n).unwrap();
        let mut want = vec![FieldSample::default(); n];
        c.eval_points_cpu(&pts, &mut want);
        let mut differ = 0;
        let mut parts = std::collections::HashSet::new();
        for ((g, w), p) in got.iter().zip(&want).zip(&pts) {
            parts.insert(format!("{:?}", c.face_part(*p)));
            if g.rgb != w.rgb {
                differ += 1;
                // Only at a boundary: a nudge of 1e-4 changes the CPU part.
                let here = c.face_part(*p);
                let near = [
                    [0.0, 1e-4, 0.0],
                    [0.0, -1e-4, 0.0],
                    [0.0, 0.0, 1e-4],
                    [0.0, 0.0, -1e-4],
                ]
                .iter()
                .any(|d| c.face_part([p[0], p[1] + d[1], p[2] + d[2]]) != here);
                assert!(
                    near,
                    "{p:?}: GPU colour {:?}, CPU {:?} away from a boundary",
                    g.rgb, w.rgb
                );
            }
        }
        println!(
            "{n} face points, {differ} colours differ (all at part boundaries), parts {parts:?}"
        );
        assert!(
            parts.len() >= 8,
            "the render does not show every painted part: {parts:?}"
        );
        assert!(differ * 1000 <= n, "{differ} of {n} colours differ");
    });
}
