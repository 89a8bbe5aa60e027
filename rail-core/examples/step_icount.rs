//! Runs `Rail::step` + `feedback` in a loop over a dense 72-beam model, for instruction
//! counting under `valgrind --tool=callgrind` (deterministic, unlike wall time):
//!
//! ```text
//! cargo build --release -p rail-core --example step_icount
//! valgrind --tool=callgrind target/release/examples/step_icount 1000 engaged
//! ```
//! and the difference between two tick counts divided by the difference in ticks is the
//! cost of one tick.

use rail_core::{Action, CueInputs, OodModel, Rail, RailConfig, StepInput, Threat};
use std::hint::black_box;

fn main() {
    let mut args = std::env::args().skip(1);
    let ticks: u32 = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let engaged = args.next().as_deref() == Some("engaged");
    let mut w = [[0.0f32; 72]; 72];
    for (i, row) in w.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate().take(i + 1) {
            *x = if i == j { 4.0 } else { 0.01 * libm::sinf((i * 72 + j) as f32) };
        }
    }
    let mut cfg = RailConfig::<72>::default();
    cfg.ood = OodModel::new([0.6; 72], w, 8.5, 2.0).expect("valid model");
    let mut rail: Box<Rail> = Box::new(Rail::new(cfg).expect("valid config"));
    let mut cues = CueInputs::<72>::clear(12.0);
    cues.ranges = core::array::from_fn(|i| 0.55 + 0.1 * libm::cosf(i as f32));
    cues.threat =
        Some(if engaged { Threat { gap: 1.0, closing_speed: 9.0 } } else { Threat { gap: 60.0, closing_speed: 1.0 } });
    let input = StepInput { cues, action: Action::new(0.05, 0.4), human: None };
    let mut acc = 0.0f32;
    for _ in 0..ticks {
        let out = rail.step(black_box(&input));
        acc += out.executed.accel;
        rail.feedback(false);
    }
    println!("{ticks} ticks, engaged={engaged}, checksum {acc}");
}
