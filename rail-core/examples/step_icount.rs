//! Runs `Rail::step` + `feedback` in a loop over a dense 72-beam model, for instruction
//! counting under `valgrind --tool=callgrind` (deterministic, unlike wall time):
//!
//! ```text
//! cargo build --release -p rail-core --example step_icount
//! valgrind --tool=callgrind target/release/examples/step_icount 1000 engaged
//! ```
//! and the difference between two tick counts divided by the difference in ticks is the
//! cost of one tick.

#[path = "scene/mod.rs"]
mod scene;
use rail_core::{Rail, RailConfig};
use scene::{dense_model, inputs};
use std::hint::black_box;

fn main() {
    let mut args = std::env::args().skip(1);
    let ticks: u32 = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let engaged = args.next().as_deref() == Some("engaged");
    let cfg = RailConfig::<72> { ood: dense_model(), ..RailConfig::default() };
    let mut rail: Box<Rail> = Box::new(Rail::new(cfg).expect("valid config"));
    let input = inputs(engaged);
    let mut acc = 0.0f32;
    for _ in 0..ticks {
        let out = rail.step(black_box(&input));
        acc += out.executed.accel;
        rail.feedback(false);
    }
    println!("{ticks} ticks, engaged={engaged}, checksum {acc}");
}
