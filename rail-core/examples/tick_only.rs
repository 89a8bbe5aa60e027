//! Wall time of a tick (`Rail::step` + `feedback`, dense 72-beam model, 9 arms) in a
//! binary that calls nothing else of rail-core, as a user's control loop does: the
//! distribution of 200-tick batches (best, percentiles) and the mean over a long run.
//!
//! Why next to `step_min`: that example also calls the OOD cue and the draw from its own
//! stage loops, and the compiler inlines and vectorises a function differently when it
//! has one caller; this binary shows what a `step`-only program gets. The percentiles
//! show why Criterion's estimate, a mean, sits above the best case on a shared VM.
//!
//! ```text
//! RUSTFLAGS="-C target-cpu=native" cargo run --profile bench -p rail-core --example tick_only
//! ```

use rail_core::{Rail, RailConfig};
use std::hint::black_box;
use std::time::Instant;

#[path = "scene/mod.rs"]
mod scene;
use scene::{dense_model, inputs};

fn main() {
    let cfg = RailConfig::<72> { ood: dense_model(), ..RailConfig::default() };
    for (name, risky) in [("nominal", false), ("engaged", true)] {
        let mut rail: Box<Rail> = Box::new(Rail::new(cfg.clone()).expect("valid config"));
        let input = inputs(risky);
        for _ in 0..50 {
            rail.step(&input);
            rail.feedback(false);
        }
        assert_eq!(rail.step(&input).audit.arm.is_some(), risky);
        let mut batches: Vec<f64> = (0..20_000)
            .map(|_| {
                let t = Instant::now();
                for _ in 0..200 {
                    black_box(rail.step(black_box(&input)));
                    rail.feedback(false);
                }
                t.elapsed().as_nanos() as f64 / 200.0
            })
            .collect();
        batches.sort_by(f64::total_cmp);
        let at = |q: f64| batches[((batches.len() - 1) as f64 * q) as usize];
        let n = 10_000_000u32;
        let t = Instant::now();
        for _ in 0..n {
            black_box(rail.step(black_box(&input)));
            rail.feedback(false);
        }
        let mean = t.elapsed().as_nanos() as f64 / f64::from(n);
        println!(
            "step/{name:8} best {:6.1}  p1 {:6.1}  median {:6.1}  p90 {:6.1}  p99 {:6.1}  mean of 10M {mean:6.1} ns",
            at(0.0),
            at(0.01),
            at(0.5),
            at(0.9),
            at(0.99)
        );
    }
}
