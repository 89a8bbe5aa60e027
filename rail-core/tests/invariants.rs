//! Property tests of the controller's invariants 1-7 (ARCHITECTURE.md), over finite
//! inputs and over NaN/inf.

mod common;

use common::*;
use proptest::prelude::*;
use rail_core::{noisy_or, Action, Flags, RailConfig};

fn simplex() -> impl Strategy<Value = [f32; 3]> {
    (0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0).prop_map(|(a, b, c)| {
        let s = a + b + c + 1e-6;
        [a / s, b / s, c / s]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    // Invariant 1: IRS range, lower bound, monotonicity, single-cue and zero cases.
    #[test]
    fn inv1_irs(w in simplex(), r in prop::array::uniform3(0.0f32..=1.0), i in 0usize..3, bump in 0.0f32..=1.0) {
        let irs = noisy_or(&w, &r).value;
        prop_assert!((0.0..=1.0).contains(&irs));
        let max_term = (0..3).map(|j| w[j] * r[j]).fold(0.0f32, f32::max);
        prop_assert!(irs >= max_term);
        let mut r2 = r;
        r2[i] = (r[i] + bump).min(1.0);
        prop_assert!(noisy_or(&w, &r2).value >= irs, "monotone in r_{i}");
        let mut one = r;
        one[i] = 1.0;
        prop_assert!(noisy_or(&w, &one).value >= w[i]);
        prop_assert_eq!(noisy_or(&w, &[0.0; 3]).value, 0.0);
    }

    #[test]
    fn inv1_irs_in_step(seq in prop::collection::vec(step_input(any_inputs(), any_action(), true), 1..40)) {
        let mut rail = rail();
        for inp in &seq {
            let out = rail.step(inp);
            let a = &out.audit;
            prop_assert!((0.0..=1.0).contains(&a.irs));
            prop_assert!((0.0..=1.0).contains(&a.irs_ema));
            for c in a.cues { prop_assert!((0.0..=1.0).contains(&c)); }
            rail.feedback(false);
        }
    }

    // Invariant 2: alpha range, monotonicity in IRS for the same prior state, rate limit.
    #[test]
    fn inv2_alpha(prefix in prop::collection::vec(step_input(finite_inputs(), valid_action(), false), 0..20),
                  x in step_input(any_inputs(), any_action(), false),
                  y in step_input(any_inputs(), any_action(), false)) {
        let mut rail = rail();
        let rate = rail.config().alpha_rate;
        for inp in &prefix {
            let prev = rail.state().alpha();
            let a = rail.step(inp).audit.alpha;
            prop_assert!((0.0..=1.0).contains(&a));
            prop_assert!((a - prev).abs() <= rate + 1e-6);
            rail.feedback(false);
        }
        let mut rx = rail.clone();
        let mut ry = rail.clone();
        let ax = rx.step(&x).audit;
        let ay = ry.step(&y).audit;
        prop_assert!((0.0..=1.0).contains(&ax.alpha) && (0.0..=1.0).contains(&ay.alpha));
        if ay.irs >= ax.irs { prop_assert!(ay.alpha >= ax.alpha, "{} {} / {} {}", ax.irs, ax.alpha, ay.irs, ay.alpha); }
        if ax.irs >= ay.irs { prop_assert!(ax.alpha >= ay.alpha); }
    }

    // Invariant 3: no authority, no human -> the policy's action, bit for bit.
    #[test]
    fn inv3_minimal_interference(seq in prop::collection::vec(step_input(any_inputs(), valid_action(), false), 1..40)) {
        let mut rail = rail();
        for inp in &seq {
            let out = rail.step(inp);
            if out.audit.alpha == 0.0 {
                prop_assert_eq!(out.executed.steer.to_bits(), inp.action.steer.to_bits());
                prop_assert_eq!(out.executed.accel.to_bits(), inp.action.accel.to_bits());
                prop_assert!(out.audit.arm.is_none());
            }
            rail.feedback(false);
        }
    }

    // Invariant 4: output finite, in range, and (no human) inside the box of a and a~.
    #[test]
    fn inv4_output_box(seq in prop::collection::vec(step_input(any_inputs(), any_action(), true), 1..40)) {
        let mut rail = rail();
        for inp in &seq {
            let out = rail.step(inp);
            let u = out.executed;
            prop_assert!(u.is_valid(), "{u:?}");
            prop_assert_eq!(u, out.audit.executed);
            if inp.human.is_none() {
                let a = if inp.action.is_finite() { inp.action.saturate() } else { out.audit.shield_action };
                let s = out.audit.shield_action;
                for (x, lo, hi) in [(u.steer, a.steer.min(s.steer), a.steer.max(s.steer)),
                                    (u.accel, a.accel.min(s.accel), a.accel.max(s.accel))] {
                    prop_assert!(x >= lo && x <= hi, "{x} not in [{lo}, {hi}]");
                }
            }
            rail.feedback(false);
        }
    }

    // Invariant 5: bad input is flagged and is maximal risk; a non-finite action is
    // replaced by the shield's.
    #[test]
    fn inv5_fail_safe(inp in step_input(any_inputs(), any_action(), false)) {
        let mut rail = rail();
        let out = rail.step(&inp);
        let a = out.audit;
        let c = &inp.cues;
        let curv_bad = !(c.kappa_plan.is_finite() && c.yaw_rate.is_finite() && c.speed.is_finite());
        let ttc_bad = c.threat.is_some_and(|t| !(t.gap.is_finite() && t.closing_speed.is_finite()));
        let ood_bad = c.ranges.iter().any(|r| !r.is_finite());
        if curv_bad { prop_assert!(a.flags.contains(Flags::CURV_INPUT_FAULT)); }
        if ttc_bad { prop_assert!(a.flags.contains(Flags::TTC_INPUT_FAULT)); }
        if ood_bad { prop_assert!(a.flags.contains(Flags::OOD_INPUT_FAULT)); }
        if a.flags.contains(Flags::CURV_INPUT_FAULT) { prop_assert_eq!(a.cues[0], 1.0); }
        if a.flags.contains(Flags::TTC_INPUT_FAULT) { prop_assert_eq!(a.cues[1], 1.0); }
        if a.flags.contains(Flags::OOD_INPUT_FAULT) { prop_assert_eq!(a.cues[2], 1.0); }
        if !inp.action.is_finite() {
            prop_assert!(a.flags.contains(Flags::ACTION_NON_FINITE));
            prop_assert!(a.arm.is_some(), "a shield must be engaged");
            prop_assert_eq!(out.executed, a.shield_action);
        }
    }

    // Invariant 6: bandit parameters finite and bounded under any feedback sequence.
    #[test]
    fn inv6_bandit_bounded(seq in prop::collection::vec((step_input(any_inputs(), any_action(), true), any::<bool>()), 1..120)) {
        let mut cfg = RailConfig::<N>::default();
        cfg.bandit.learning_rate = 5.0; // aggressive, to reach the bounds quickly
        cfg.bandit.horizon = 3;
        cfg.authority.tau = 0.05;
        cfg.authority.full = 0.2;
        let mut rail = rail_core::Rail::<N, 9>::new(cfg).unwrap();
        let bound = rail.config().bandit.theta_max;
        for (inp, takeover) in &seq {
            rail.step(inp);
            rail.feedback(*takeover);
            let b = rail.state().bandit();
            prop_assert!(b.theta().iter().flatten().all(|t| t.is_finite() && t.abs() <= bound));
            prop_assert!(b.temperature().is_finite() && b.temperature() > 0.0);
        }
    }
}

#[test]
fn non_finite_action_on_a_calm_road_still_gets_a_safe_action() {
    let mut rail = rail();
    let inp = rail_core::StepInput {
        cues: rail_core::CueInputs::clear(10.0),
        action: Action::new(f32::NAN, 0.5),
        human: None,
    };
    let out = rail.step(&inp);
    assert!(out.audit.flags.contains(Flags::ACTION_NON_FINITE));
    assert_eq!(out.audit.alpha, 0.0);
    assert!(out.executed.is_valid());
    assert_eq!(out.executed, out.audit.shield_action);
}
