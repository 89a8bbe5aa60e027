//! End-to-end behaviour of the controller against hand-worked scenarios.

mod common;

use common::*;
use rail_core::{Action, Cue, CueInputs, Flags, StepInput, Threat};

fn calm() -> CueInputs<N> {
    CueInputs { ranges: [0.8; N], ..CueInputs::clear(10.0) }
}

#[test]
fn ttc_collapse_raises_irs_and_engages_a_shield_within_the_rate_limit() {
    let mut rail = rail();
    let a = Action::new(0.0, 0.5);
    for _ in 0..5 {
        let out = rail.step(&StepInput { cues: calm(), action: a, human: None });
        assert_eq!(out.executed, a);
        rail.feedback(false);
    }
    let mut alphas = std::vec::Vec::new();
    for _ in 0..10 {
        let cues = CueInputs { threat: Some(Threat { gap: 0.5, closing_speed: 8.0 }), ..calm() };
        let out = rail.step(&StepInput { cues, action: a, human: None });
        assert_eq!(out.audit.dominant, Cue::Ttc);
        // r_ttc = exp(-0.5 / (2 * 8)) = 0.969; with the small OOD term of a mean scan,
        // IRS = 1 - (1 - 0.4 * 0.969) (1 - 0.3 r_ood) ~ 0.39
        let r_ttc = libm::expf(-0.5 / 16.0);
        assert!((out.audit.cues[1] - r_ttc).abs() < 1e-6);
        assert_eq!(out.audit.cues[0], 0.0);
        let want = 1.0 - (1.0 - 0.4 * r_ttc) * (1.0 - 0.3 * out.audit.cues[2]);
        assert!((out.audit.irs - want).abs() < 1e-6);
        alphas.push(out.audit.alpha);
        rail.feedback(false);
    }
    assert_eq!(alphas[0], 0.0, "EMA of 0.19 is under tau");
    assert!(alphas.windows(2).all(|w| w[1] >= w[0]));
    // Converged: the EMA sits at the IRS (~0.39) and the rate limit no longer binds, so
    // alpha is the authority map's smoothstep at s = (0.39 - 0.3) / 0.3, about 0.2.
    let last = *alphas.last().unwrap();
    let ema = rail.state().irs_ema();
    assert!((last - rail.config().authority.alpha(ema)).abs() < 1e-6);
    assert!(last > 0.15 && last < 0.3, "{last}");
}

#[test]
fn human_override_always_wins_and_fails_pending_decisions() {
    let mut rail = rail();
    let risky =
        CueInputs { threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }), kappa_plan: 0.1, yaw_rate: -1.0, ..calm() };
    for _ in 0..6 {
        rail.step(&StepInput { cues: risky, action: Action::new(0.3, 0.9), human: None });
        rail.feedback(false);
    }
    let pending_before = rail.state().pending().count();
    assert!(pending_before > 0);
    let h = Action::new(-0.25, -1.0);
    let out = rail.step(&StepInput { cues: risky, action: Action::new(0.3, 0.9), human: Some(h) });
    assert_eq!(out.executed, h);
    assert!(out.audit.flags.contains(Flags::HUMAN_OVERRIDE));
    let report = rail.feedback(false);
    assert_eq!(usize::from(report.failures), pending_before + 1);
    assert_eq!(report.successes, 0);
    assert_eq!(rail.state().pending().count(), 0);
}

#[test]
fn decisions_succeed_after_the_horizon() {
    let mut rail = rail();
    let horizon = rail.config().bandit.horizon as usize;
    let risky = CueInputs { threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }), ..calm() };
    let mut successes = 0;
    let mut engaged = 0;
    for _ in 0..(horizon + 10) {
        let out = rail.step(&StepInput { cues: risky, action: Action::new(0.0, 0.5), human: None });
        engaged += out.audit.arm.is_some() as usize;
        successes += rail.feedback(false).successes as usize;
    }
    assert!(engaged > 10);
    // Every decision at least `horizon` ticks old has been scored.
    assert_eq!(successes + rail.state().pending().count(), engaged);
    assert!(rail.state().pending().count() <= horizon);
    assert!(rail.state().bandit().updates() as usize == successes);
}

#[test]
fn human_with_nan_channel_keeps_controller_value_for_it() {
    let mut rail = rail();
    let out =
        rail.step(&StepInput { cues: calm(), action: Action::new(0.2, 0.1), human: Some(Action::new(f32::NAN, 3.0)) });
    assert_eq!(out.executed, Action::new(0.2, 1.0));
    assert!(out.audit.flags.contains(Flags::HUMAN_NON_FINITE));
    assert!(!out.audit.flags.contains(Flags::HUMAN_OUT_OF_RANGE), "only the finite channel was out of range");
}

#[test]
fn shields_only_touch_their_channel_through_the_controller() {
    let mut rail = rail();
    let risky = CueInputs {
        threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }),
        kappa_plan: 0.05,
        yaw_rate: 2.0,
        ranges: [0.0; N],
        ..calm()
    };
    let a = Action::new(0.4, 0.6);
    let mut seen = [false; 3];
    for _ in 0..400 {
        let out = rail.step(&StepInput { cues: risky, action: a, human: None });
        if let Some(k) = out.audit.arm {
            let shield = rail.config().bandit.arms[k as usize].shield;
            seen[shield as usize] = true;
            let s = out.audit.shield_action;
            match shield {
                0 => assert_eq!(s.accel, a.accel, "steering guard kept accel"),
                _ => assert_eq!(s.steer, a.steer, "longitudinal shields kept steering"),
            }
        }
        rail.feedback(false);
    }
    assert!(seen.iter().all(|s| *s), "every shield was tried: {seen:?}");
}

#[test]
fn same_seed_same_run() {
    let run = || {
        let mut rail = rail();
        let mut out = std::vec::Vec::new();
        for i in 0..200 {
            let gap = 30.0 - (i % 40) as f32 * 0.75;
            let cues = CueInputs { threat: Some(Threat { gap, closing_speed: 6.0 }), ..calm() };
            let o = rail.step(&StepInput { cues, action: Action::new(0.0, 0.4), human: None });
            out.push((o.audit.arm, o.executed.steer.to_bits(), o.executed.accel.to_bits()));
            rail.feedback(i % 37 == 0);
        }
        out
    };
    assert_eq!(run(), run());
}

#[test]
fn the_audit_records_the_chosen_arms_probability() {
    let mut rail = rail();
    let a = Action::new(0.0, 0.5);
    let cues = CueInputs { threat: Some(Threat { gap: 0.5, closing_speed: 8.0 }), ..calm() };
    let mut engaged = 0;
    for _ in 0..200 {
        // The temperature the draw will use: the one before this tick's feedback.
        let t = rail.state().bandit().temperature();
        let out = rail.step(&StepInput { cues, action: a, human: None });
        let au = &out.audit;
        match au.arm {
            None => assert_eq!(au.arm_probability, 0.0),
            Some(k) => {
                engaged += 1;
                // The softmax of the recorded scores, in f64 with libm as the oracle.
                let m = au.scores.iter().fold(f64::NEG_INFINITY, |m, z| m.max(f64::from(*z)));
                let w: std::vec::Vec<f64> =
                    au.scores.iter().map(|z| libm::exp((f64::from(*z) - m) / f64::from(t))).collect();
                let p = w[usize::from(k)] / w.iter().sum::<f64>();
                assert!((f64::from(au.arm_probability) - p).abs() < 1e-5, "{} vs {p}", au.arm_probability);
                assert!(au.arm_probability > 0.0 && au.arm_probability <= 1.0);
            }
        }
        rail.feedback(false);
    }
    assert!(engaged > 100, "{engaged}");
}
