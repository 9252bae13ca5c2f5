//! Prints how fast the CPU reference of `reference_character` evaluates, in points per second
//! (one thread), and how long ground-truth surface sampling takes.
//!
//! `cargo run --release --example reference_character_bench`

use std::time::Instant;

#[allow(dead_code)]
#[path = "../tests/support/quality.rs"]
mod quality;

use quality::chamfer_f1;
use stdgen::field::reference::SplitMix64;
use stdgen::field::Layer;
use stdgen::field::{Field, FieldSample, ReferenceCharacter};

fn main() {
    let c = ReferenceCharacter::new();
    let n = 2_000_000;
    let mut rng = SplitMix64(1);
    let pts: Vec<[f32; 3]> = (0..n)
        .map(|_| {
            [
                rng.next_f32() * 1.4 - 0.7,
                rng.next_f32() * 1.4 - 0.7,
                rng.next_f32() * 2.1 - 1.05,
            ]
        })
        .collect();
    let mut out = vec![FieldSample::default(); n];
    c.eval_points_cpu(&pts, &mut out); // warm-up
    let t = Instant::now();
    c.eval_points_cpu(&pts, &mut out);
    let dt = t.elapsed().as_secs_f64();
    let inside = out.iter().filter(|s| s.sdf < 0.0).count();
    println!(
        "eval_points_cpu: {n} points in {:.3} s = {:.2} M points/s (one thread; {inside} inside)",
        dt,
        n as f64 / dt / 1e6
    );
    let mut sets = Vec::new();
    for layer in [Layer::Body, Layer::Cloth, Layer::Hair] {
        let t = Instant::now();
        let s = c.sample_surface(layer, 200_000, 2);
        println!(
            "sample_surface({}, 200000): {} points in {:.2} s",
            layer.name(),
            s.len(),
            t.elapsed().as_secs_f64()
        );
        sets.push(s);
    }
    let other = c.sample_surface(Layer::Body, 200_000, 3);
    let t = Instant::now();
    let m = chamfer_f1(&other, &sets[0], 0.005);
    println!(
        "chamfer_f1(200000 x 200000): {:.2} s (two body samplings: chamfer {:.6}, F1@0.005 {:.4})",
        t.elapsed().as_secs_f64(),
        m.chamfer,
        m.f1
    );
}
