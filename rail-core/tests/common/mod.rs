//! Strategies shared by the property tests.
#![allow(dead_code)]

use proptest::prelude::*;
use rail_core::{Action, CueInputs, StepInput, Threat};

pub const N: usize = 8;

/// Any f32 a broken sensor might produce, weighted toward plausible values.
pub fn any_f32(lo: f32, hi: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => lo..hi,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => -1e9f32..1e9f32,
        1 => Just(0.0f32),
        1 => Just(-0.0f32),
    ]
}

pub fn finite_inputs() -> impl Strategy<Value = CueInputs<N>> {
    (
        -0.2f32..0.2,
        -1.0f32..1.0,
        0.0f32..40.0,
        prop::option::of((0.0f32..100.0, -20.0f32..20.0)),
        prop::array::uniform8(0.0f32..=1.0),
    )
        .prop_map(|(k, y, v, t, r)| CueInputs {
            kappa_plan: k,
            yaw_rate: y,
            speed: v,
            threat: t.map(|(gap, closing_speed)| Threat { gap, closing_speed }),
            ranges: r,
        })
}

pub fn any_inputs() -> impl Strategy<Value = CueInputs<N>> {
    (
        any_f32(-0.2, 0.2),
        any_f32(-1.0, 1.0),
        any_f32(0.0, 40.0),
        prop::option::of((any_f32(0.0, 100.0), any_f32(-20.0, 20.0))),
        prop::array::uniform8(any_f32(0.0, 1.0)),
    )
        .prop_map(|(k, y, v, t, r)| CueInputs {
            kappa_plan: k,
            yaw_rate: y,
            speed: v,
            threat: t.map(|(gap, closing_speed)| Threat { gap, closing_speed }),
            ranges: r,
        })
}

pub fn valid_action() -> impl Strategy<Value = Action> {
    (-1.0f32..=1.0, -1.0f32..=1.0).prop_map(|(s, a)| Action::new(s, a))
}

pub fn any_action() -> impl Strategy<Value = Action> {
    (any_f32(-1.0, 1.0), any_f32(-1.0, 1.0)).prop_map(|(s, a)| Action::new(s, a))
}

pub fn step_input(
    cues: impl Strategy<Value = CueInputs<N>>,
    action: impl Strategy<Value = Action>,
    human: bool,
) -> impl Strategy<Value = StepInput<N>> {
    let h = if human { prop::option::weighted(0.2, any_action()).boxed() } else { Just(None).boxed() };
    (cues, action, h).prop_map(|(cues, action, human)| StepInput { cues, action, human })
}

pub type TestRail = rail_core::Rail<N, 9>;

pub fn rail() -> TestRail {
    // A sharper OOD model than the default so ranges move the cue in tests.
    let cfg = rail_core::RailConfig::<N> {
        ood: rail_core::OodModel::isotropic(0.8, 0.2).unwrap(),
        ..rail_core::RailConfig::default()
    };
    rail_core::Rail::new(cfg).unwrap()
}
