//! Drives `Rail::step` / `Rail::feedback` with arbitrary decoded input sequences and
//! asserts the runtime invariants on every tick.
//!
//! `cargo +nightly fuzz run step -- -max_total_time=60` from this folder.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use rail_core::{Action, CueInputs, Flags, Rail, RailConfig, StepInput, Threat};

const N: usize = 72;

#[derive(Arbitrary, Debug)]
struct Tick {
    kappa_plan: f32,
    yaw_rate: f32,
    speed: f32,
    threat: Option<(f32, f32)>,
    /// A few beams are set explicitly; the rest keep the previous scan.
    beams: Vec<(u8, f32)>,
    action: (f32, f32),
    human: Option<(f32, f32)>,
    takeover: bool,
}

#[derive(Arbitrary, Debug)]
struct Run {
    seed: u64,
    horizon: u8,
    tau: u8,
    ticks: Vec<Tick>,
}

fuzz_target!(|run: Run| {
    let mut cfg = RailConfig::<N>::default();
    cfg.bandit.seed = run.seed;
    cfg.bandit.horizon = u16::from(run.horizon % 64).max(1);
    cfg.authority.tau = f32::from(run.tau % 50) / 100.0;
    cfg.authority.full = cfg.authority.tau + 0.2;
    let Ok(mut rail) = Rail::<N, 9>::new(cfg) else { return };
    let rate = rail.config().alpha_rate;
    let theta_max = rail.config().bandit.theta_max;
    let mut ranges = [0.8f32; N];
    for t in run.ticks.iter().take(512) {
        for (i, r) in &t.beams {
            ranges[usize::from(*i) % N] = *r;
        }
        let cues = CueInputs {
            kappa_plan: t.kappa_plan,
            yaw_rate: t.yaw_rate,
            speed: t.speed,
            threat: t.threat.map(|(gap, closing_speed)| Threat { gap, closing_speed }),
            ranges,
        };
        let input = StepInput {
            cues,
            action: Action::new(t.action.0, t.action.1),
            human: t.human.map(|h| Action::new(h.0, h.1)),
        };
        let prev_alpha = rail.state().alpha();
        let out = rail.step(&input);
        let a = &out.audit;
        assert!(out.executed.is_valid(), "executed {:?}", out.executed);
        assert!((0.0..=1.0).contains(&a.irs) && (0.0..=1.0).contains(&a.irs_ema));
        assert!((0.0..=1.0).contains(&a.alpha));
        assert!((a.alpha - prev_alpha).abs() <= rate + 1e-6);
        assert!(a.cues.iter().all(|c| (0.0..=1.0).contains(c)));
        if a.flags.contains(Flags::CURV_INPUT_FAULT) {
            assert_eq!(a.cues[0], 1.0);
        }
        if a.flags.contains(Flags::TTC_INPUT_FAULT) {
            assert_eq!(a.cues[1], 1.0);
        }
        if a.flags.contains(Flags::OOD_INPUT_FAULT) {
            assert_eq!(a.cues[2], 1.0);
        }
        if input.human.is_none() {
            if a.alpha == 0.0 && input.action.is_valid() {
                assert_eq!(out.executed.steer.to_bits(), input.action.steer.to_bits());
                assert_eq!(out.executed.accel.to_bits(), input.action.accel.to_bits());
            }
            if !input.action.is_finite() {
                assert_eq!(out.executed, a.shield_action);
            }
        }
        rail.feedback(t.takeover);
        let b = rail.state().bandit();
        assert!(b.theta().iter().flatten().all(|x| x.is_finite() && x.abs() <= theta_max));
    }
});
