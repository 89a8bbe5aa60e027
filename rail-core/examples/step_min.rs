//! Best-case wall time of one tick (`Rail::step` + `feedback`, dense 72-beam model, 9
//! arms) and of the OOD cue: the minimum over 400 batches of 200 ticks, and the minimum
//! of that over `RUNS` runs of the whole measurement.
//!
//! Why next to criterion: on a shared 2-core VM criterion's mean moves by up to 1.5x
//! between identical runs; the minimum over many short batches filters out the other
//! tenants' interference and is stable to ~1 %, so two builds can be compared reliably.
//! It is a best case, not a worst case.
//!
//! ```text
//! cargo run --release -p rail-core --example step_min [RUNS]
//! RUSTFLAGS="-C target-cpu=native" cargo run --release -p rail-core --example step_min
//! ```

use rail_core::bandit::BanditState;
use rail_core::{BanditConfig, Rail, RailConfig};
use std::hint::black_box;
use std::time::Instant;

#[path = "scene/mod.rs"]
mod scene;
use scene::{dense_model, inputs};

/// Nanoseconds per call of `f`: the fastest of 400 batches of 200 calls.
fn min_ns(mut f: impl FnMut()) -> f64 {
    let mut best = f64::MAX;
    for _ in 0..400 {
        let t = Instant::now();
        for _ in 0..200 {
            f();
        }
        best = best.min(t.elapsed().as_nanos() as f64 / 200.0);
    }
    best
}

fn main() {
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let cfg = RailConfig::<72> { ood: dense_model(), ..RailConfig::default() };
    let mut rails: Vec<(&str, bool, Box<Rail>)> = [("step/nominal", false), ("step/engaged", true)]
        .into_iter()
        .map(|(name, risky)| {
            let mut rail: Box<Rail> = Box::new(Rail::new(cfg.clone()).expect("valid config"));
            for _ in 0..50 {
                rail.step(&inputs(risky));
                rail.feedback(false);
            }
            assert_eq!(rail.step(&inputs(risky)).audit.arm.is_some(), risky);
            (name, risky, rail)
        })
        .collect();
    let model = dense_model();
    let ranges = inputs(false).cues.ranges;
    let mut bandit = BanditState::new(&BanditConfig::standard());
    let mut z = [0.0f32; 9];
    let mut best = [f64::MAX; 4];
    for _ in 0..runs {
        for (k, (_, risky, rail)) in rails.iter_mut().enumerate() {
            let inp = inputs(*risky);
            best[k] = best[k].min(min_ns(|| {
                black_box(rail.step(black_box(&inp)));
                rail.feedback(false);
            }));
        }
        best[2] = best[2].min(min_ns(|| {
            black_box(black_box(&model).evaluate(black_box(&ranges)));
        }));
        best[3] = best[3].min(min_ns(|| {
            black_box(bandit.select(black_box(&[0.2, 0.9, 0.4]), black_box(&mut z)));
        }));
    }
    let names = [rails[0].0, rails[1].0, "stage/cue_ood_72", "stage/bandit_select_9"];
    for (name, ns) in names.iter().zip(best) {
        println!("{name:24} {ns:7.1} ns");
    }
}
