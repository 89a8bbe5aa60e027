//! The scene every tick benchmark runs (criterion's `benches/step.rs`, the `step_min`
//! and `step_icount` examples), kept in one place so their figures are of the same work.
//! Included with `#[path]`; not an example of its own.

use rail_core::{Action, CueInputs, OodModel, StepInput, Threat};

/// A dense (full lower triangle) 72-beam whitening factor, so a tick pays for every one
/// of the 2,628 multiply-adds a calibrated model costs.
pub fn dense_model() -> OodModel<72> {
    let mut w = [[0.0f32; 72]; 72];
    for (i, row) in w.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate().take(i + 1) {
            *x = if i == j { 4.0 } else { 0.01 * libm::sinf((i * 72 + j) as f32) };
        }
    }
    OodModel::new([0.6; 72], w, 8.5, 2.0).expect("valid model")
}

/// A tick's inputs: a calm road (`risky = false`: the shield stays off) or a closing
/// obstacle 1 m ahead (`risky = true`: the bandit draws a shield every tick).
pub fn inputs(risky: bool) -> StepInput<72> {
    let mut cues = CueInputs::<72>::clear(12.0);
    cues.ranges = core::array::from_fn(|i| 0.55 + 0.1 * libm::cosf(i as f32));
    cues.kappa_plan = 0.01;
    cues.yaw_rate = 0.12;
    cues.threat =
        Some(if risky { Threat { gap: 1.0, closing_speed: 9.0 } } else { Threat { gap: 60.0, closing_speed: 1.0 } });
    StepInput { cues, action: Action::new(0.05, 0.4), human: None }
}
