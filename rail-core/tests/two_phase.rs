//! `propose` + `commit` is `step`: both against a reference copy of the single-phase
//! tick as it was before the split (`Reference` below), over arbitrary input sequences
//! with NaN/inf, human overrides, takeovers and skipped feedback; stale proposals are
//! refused without touching the state; `begin_episode` keeps the bandit and clears the
//! episode.

mod common;

use common::*;
use proptest::prelude::*;
use rail_core::authority::{rate_limit, Ema};
use rail_core::bandit::BanditState;
use rail_core::math::{clamp_nan_lo, unit};
use rail_core::{
    noisy_or, Action, AuditRecord, CueInputs, Flags, Pending, Rail, RailConfig, ShieldContext, ShieldSet,
    StandardShields, StepInput, StepOutput, Threat,
};
use std::collections::VecDeque;

/// The tick and the feedback exactly as the single-phase `Rail::step` computed them,
/// written against the crate's public parts: the oracle of the split.
struct Reference<const D: usize> {
    config: RailConfig<N, 9>,
    shields: StandardShields,
    tick: u32,
    ema: Ema,
    alpha: f32,
    bandit: BanditState<9>,
    pending: VecDeque<Pending>,
    takeover: bool,
}

fn sat1(x: f32) -> f32 {
    if x >= 1.0 {
        1.0
    } else if x <= -1.0 {
        -1.0
    } else if x.is_nan() {
        0.0
    } else {
        x
    }
}

fn blend(a: f32, b: f32, alpha: f32) -> f32 {
    let x = (1.0 - alpha) * a + alpha * b;
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    clamp_nan_lo(x, lo, hi)
}

impl<const D: usize> Reference<D> {
    fn new(config: RailConfig<N, 9>) -> Self {
        let bandit = BanditState::new(&config.bandit);
        Self {
            config,
            shields: StandardShields::default(),
            tick: 0,
            ema: Ema::new(),
            alpha: 0.0,
            bandit,
            pending: VecDeque::new(),
            takeover: false,
        }
    }

    fn apply_arm(&self, k: u8, a: Action, ctx: &ShieldContext) -> Action {
        let Some(arm) = self.config.bandit.arms.get(usize::from(k)) else {
            return a;
        };
        let idx = usize::from(arm.shield);
        let proposal = self.shields.apply(idx, a, ctx, arm.gain);
        match self.shields.channel(idx) {
            Some(ch) => a.with(ch, sat1(proposal.get(ch))),
            None => a,
        }
    }

    fn step(&mut self, input: &StepInput<N>) -> StepOutput<9> {
        let cfg = &self.config;
        self.tick = self.tick.wrapping_add(1);
        let mut flags = Flags::EMPTY;
        let cues_in = &input.cues;

        let curv = cfg.curvature.evaluate(cues_in.kappa_plan, cues_in.yaw_rate, cues_in.speed);
        let ttc = cfg.ttc.evaluate(cues_in.threat.as_ref());
        let ood = cfg.ood.evaluate(&cues_in.ranges);
        flags.set_if(Flags::CURV_INPUT_FAULT, curv.fault);
        flags.set_if(Flags::TTC_INPUT_FAULT, ttc.fault);
        flags.set_if(Flags::OOD_INPUT_FAULT, ood.fault);
        let c = [curv.risk, ttc.risk, ood.risk];

        let irs = noisy_or(&cfg.weights, &c);
        let ema = self.ema.update(irs.value, cfg.ema_beta);
        flags.set_if(Flags::ABOVE_THRESHOLD, ema > cfg.authority.tau);
        let target = cfg.authority.alpha(ema);
        let limited = rate_limit(self.alpha, target, cfg.alpha_rate);
        flags.set_if(Flags::RATE_LIMITED, limited != target);
        let alpha = unit(limited, 1.0);
        self.alpha = alpha;

        let a_in = input.action;
        let a_finite = a_in.is_finite();
        flags.set_if(Flags::ACTION_NON_FINITE, !a_finite);
        flags.set_if(Flags::ACTION_OUT_OF_RANGE, a_finite && !a_in.is_valid());
        let a = if a_finite { a_in.saturate() } else { Action::ZERO };

        let mut scores = [0.0f32; 9];
        let engage = alpha > 0.0 || !a_finite;
        let (arm, arm_probability, a_shield) = if engage {
            let sel = self.bandit.select(&c, &mut scores);
            let ctx = ShieldContext::from_inputs(cues_in, self.config.curvature.speed_max);
            let a_tilde = self.apply_arm(sel.arm, a, &ctx);
            (Some(sel.arm), sel.probability, a_tilde)
        } else {
            scores = self.bandit.scores(&c);
            (None, 0.0, a)
        };
        flags.set_if(Flags::SHIELD_ACTIVE, arm.is_some());

        let base = if a_finite { a } else { a_shield };
        let mut u = if alpha == 0.0 {
            base
        } else {
            Action::new(blend(base.steer, a_shield.steer, alpha), blend(base.accel, a_shield.accel, alpha))
        };

        let mut takeover = false;
        if let Some(h) = input.human {
            takeover = true;
            flags.insert(Flags::HUMAN_OVERRIDE);
            flags.set_if(Flags::HUMAN_NON_FINITE, !h.is_finite());
            flags.set_if(Flags::HUMAN_OUT_OF_RANGE, h.is_finite() && !h.is_valid());
            let pick = |x: f32, fallback: f32| if x.is_finite() { sat1(x) } else { fallback };
            u = Action::new(pick(h.steer, u.steer), pick(h.accel, u.accel));
        }
        let executed = u.saturate();

        if takeover {
            self.takeover = true;
        }
        if let Some(k) = arm {
            let p = Pending { tick: self.tick, arm: k, context: c, effort: a_shield.distance(&a) };
            if self.pending.len() == D {
                self.pending.pop_front();
                flags.insert(Flags::FEEDBACK_OVERFLOW);
            }
            self.pending.push_back(p);
        }

        let audit = AuditRecord {
            tick: self.tick,
            cues: c,
            irs: irs.value,
            irs_ema: ema,
            dominant: irs.dominant,
            alpha,
            arm,
            arm_probability,
            scores,
            action: a_in,
            shield_action: a_shield,
            executed,
            flags,
        };
        StepOutput { executed, audit }
    }

    fn feedback(&mut self, takeover: bool) -> (u16, u16) {
        let cfg = &self.config.bandit;
        let failed = takeover || self.takeover;
        self.takeover = false;
        let (mut successes, mut failures) = (0u16, 0u16);
        let horizon = u32::from(cfg.horizon);
        while let Some(p) = self.pending.front().copied() {
            let age = self.tick.wrapping_sub(p.tick);
            let success = if failed {
                false
            } else if age >= horizon {
                true
            } else {
                break;
            };
            self.pending.pop_front();
            let f = if success { 1.0 } else { 0.0 } - cfg.effort_penalty * p.effort;
            self.bandit.update(cfg, p.arm, &p.context, f);
            if success {
                successes += 1;
            } else {
                failures += 1;
            }
        }
        (successes, failures)
    }
}

/// Bit patterns of everything in an output, so `-0.0 != 0.0` and NaN payloads count.
fn bits(out: &StepOutput<9>) -> Vec<u32> {
    let a = &out.audit;
    let mut v = vec![a.tick, a.flags.bits(), a.dominant as u32, a.arm.map_or(u32::MAX, u32::from)];
    let fs = [a.irs, a.irs_ema, a.alpha, a.arm_probability];
    let acts = [out.executed, a.action, a.shield_action, a.executed];
    v.extend(a.cues.iter().chain(&fs).chain(&a.scores).map(|x| x.to_bits()));
    v.extend(acts.iter().flat_map(|x| [x.steer.to_bits(), x.accel.to_bits()]));
    v
}

/// The controller's state against the reference's, bit for bit.
fn same_state<const D: usize>(rail: &Rail<N, 9, StandardShields, D>, r: &Reference<D>) -> Result<(), TestCaseError> {
    let st = rail.state();
    prop_assert_eq!(st.tick(), r.tick);
    prop_assert_eq!(st.irs_ema().to_bits(), r.ema.value().to_bits());
    prop_assert_eq!(st.alpha().to_bits(), r.alpha.to_bits());
    prop_assert_eq!(st.bandit(), &r.bandit);
    prop_assert_eq!(st.takeover_latched(), r.takeover);
    let pending: Vec<Pending> = st.pending().copied().collect();
    let want: Vec<Pending> = r.pending.iter().copied().collect();
    prop_assert_eq!(pending, want);
    Ok(())
}

/// How a tick of the sequence is run and closed.
#[derive(Clone, Copy, Debug)]
struct Tick {
    input: StepInput<N>,
    two_phase: bool,
    /// `None`: no feedback this tick (the ring fills up); `Some(t)`: `feedback(t)`.
    feedback: Option<bool>,
}

fn ticks() -> impl Strategy<Value = Vec<Tick>> {
    let risky = (any_inputs(), 0.0f32..3.0, -20.0f32..20.0)
        .prop_map(|(cues, gap, closing_speed)| CueInputs { threat: Some(Threat { gap, closing_speed }), ..cues });
    let cues = prop_oneof![2 => any_inputs(), 1 => finite_inputs(), 2 => risky];
    let tick =
        (step_input(cues, any_action(), true), any::<bool>(), prop::option::weighted(0.8, prop::bool::weighted(0.1)))
            .prop_map(|(input, two_phase, feedback)| Tick { input, two_phase, feedback });
    prop::collection::vec(tick, 1..120)
}

fn check_against_reference<const D: usize>(seq: &[Tick]) -> Result<(), TestCaseError> {
    let cfg = rail().config().clone();
    let mut rail = Rail::<N, 9, StandardShields, D>::new(cfg.clone()).unwrap();
    let mut reference = Reference::<D>::new(cfg);
    for (i, t) in seq.iter().enumerate() {
        let want = reference.step(&t.input);
        let got = if t.two_phase {
            let p = rail.propose(&t.input.cues, t.input.action);
            if t.input.human.is_none() {
                // Without a human the proposal already is the tick.
                prop_assert_eq!(bits(&StepOutput { executed: p.executed(), audit: *p.audit() }), bits(&want));
            }
            rail.commit(p, t.input.human).unwrap()
        } else {
            rail.step(&t.input)
        };
        prop_assert_eq!(bits(&got), bits(&want), "tick {}", i);
        if let Some(takeover) = t.feedback {
            let report = rail.feedback(takeover);
            prop_assert_eq!((report.successes, report.failures), reference.feedback(takeover), "feedback {}", i);
        }
        same_state(&rail, &reference)?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn propose_commit_equals_the_single_phase_tick(seq in ticks()) {
        check_against_reference::<64>(&seq)?;
    }

    /// A ring barely longer than the horizon overflows when feedback is skipped.
    #[test]
    fn propose_commit_equals_the_single_phase_tick_with_a_short_ring(seq in ticks()) {
        check_against_reference::<21>(&seq)?;
    }

    /// Any state change between `propose` and `commit` makes the proposal stale; the
    /// refusal changes nothing, and the controller goes on as one that never saw it.
    #[test]
    fn stale_proposals_are_refused_and_change_nothing(
        prefix in prop::collection::vec(step_input(any_inputs(), any_action(), true), 0..30),
        x in step_input(any_inputs(), any_action(), true),
        y in step_input(any_inputs(), any_action(), true),
        change in 0usize..6,
    ) {
        let mut rail = rail();
        for inp in &prefix {
            rail.step(inp);
            rail.feedback(false);
        }
        let stale = rail.propose(&x.cues, x.action);
        match change {
            0 => { rail.step(&y); }
            1 => { rail.feedback(false); }
            2 => rail.reset(),
            3 => { rail.begin_episode(); }
            4 => rail.reconfigure(|_| Ok(())).unwrap(),
            _ => {
                let fresh = rail.propose(&y.cues, y.action);
                rail.commit(fresh, y.human).unwrap();
            }
        }
        let mut twin = rail.clone();
        let err = rail.commit(stale, x.human).unwrap_err();
        prop_assert_eq!(err.proposed_tick, stale.tick());
        prop_assert_eq!(err.state_tick, rail.state().tick());
        // Refused means untouched: the next ticks match a copy taken before the refusal.
        for inp in [&x, &y] {
            prop_assert_eq!(bits(&rail.step(inp)), bits(&twin.step(inp)));
            prop_assert_eq!(rail.feedback(false), twin.feedback(false));
        }
    }
}

#[test]
fn a_proposal_commits_once() {
    let mut rail = rail();
    let input = StepInput { cues: CueInputs::clear(5.0), action: Action::new(0.2, 0.1), human: None };
    let p = rail.propose(&input.cues, input.action);
    assert_eq!(p.tick(), 1);
    assert_eq!(rail.state().tick(), 0, "propose changes nothing");
    let out = rail.commit(p, None).unwrap();
    assert_eq!(out.audit.tick, 1);
    assert_eq!(rail.commit(p, None).unwrap_err().state_tick, 1);
}

#[test]
fn a_proposal_from_another_controller_at_another_tick_is_refused() {
    let mut a = rail();
    let mut b = rail();
    let input = StepInput { cues: CueInputs::clear(5.0), action: Action::ZERO, human: None };
    b.step(&input);
    let from_b = b.propose(&input.cues, input.action);
    assert_eq!(from_b.tick(), 2);
    assert!(a.commit(from_b, None).is_err());
    assert_eq!(a.state().tick(), 0);
    // A clone in the same state is the same controller as far as a tick goes.
    let twin = a.clone();
    let p = twin.propose(&input.cues, input.action);
    assert!(a.commit(p, None).is_ok());
}

#[test]
fn a_human_action_on_commit_overrides_the_proposal() {
    let mut rail = rail();
    let risky = CueInputs { threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }), ..CueInputs::clear(10.0) };
    for _ in 0..6 {
        rail.step(&StepInput { cues: risky, action: Action::new(0.3, 0.9), human: None });
        rail.feedback(false);
    }
    let p = rail.propose(&risky, Action::new(0.3, 0.9));
    assert!(p.audit().arm.is_some(), "the shield is engaged by now");
    assert!(!p.audit().flags.contains(Flags::HUMAN_OVERRIDE));
    let before = rail.state().pending().count();
    // A NaN steer keeps the controller's steer; the brake is the human's.
    let out = rail.commit(p, Some(Action::new(f32::NAN, -1.0))).unwrap();
    assert_eq!(out.executed, Action::new(p.executed().steer, -1.0));
    assert!(out.audit.flags.contains(Flags::HUMAN_OVERRIDE | Flags::HUMAN_NON_FINITE));
    assert!(rail.state().takeover_latched());
    assert_eq!(rail.state().pending().count(), before + 1);
    assert_eq!(usize::from(rail.feedback(false).failures), before + 1);
}

#[test]
fn begin_episode_keeps_the_bandit_and_clears_the_episode() {
    let mut rail = rail();
    let risky = CueInputs { threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }), ..CueInputs::clear(10.0) };
    let a = Action::new(0.0, 0.5);
    for i in 0..60 {
        // Successes after the horizon move the bandit; a takeover at the end latches.
        let human = (i == 59).then_some(Action::new(0.0, -1.0));
        rail.step(&StepInput { cues: risky, action: a, human });
        if i < 59 {
            rail.feedback(false);
        }
    }
    let before = rail.state().clone();
    assert!(before.bandit().updates() > 0, "the bandit has learned something");
    assert!(before.alpha() > 0.0 && before.irs_ema() > 0.0 && before.takeover_latched());
    let pending = before.pending().count();
    assert!(pending > 0);

    assert_eq!(usize::from(rail.begin_episode()), pending);
    let st = rail.state();
    assert_eq!(st.pending().count(), 0);
    assert_eq!(st.alpha(), 0.0);
    assert_eq!(st.irs_ema(), 0.0);
    assert!(!st.takeover_latched());
    assert_eq!(st.bandit(), before.bandit(), "parameters, temperature, count and generator kept");
    assert_eq!(st.tick(), before.tick(), "ticks run on");
    // Dropped, not scored: the bandit does not move on the next feedback.
    assert_eq!(rail.feedback(false), Default::default());
    assert_eq!(rail.state().bandit(), before.bandit());

    // The next tick starts the episode afresh: the EMA primes on the first IRS, the
    // authority ramps from zero at the rate limit.
    let out = rail.step(&StepInput { cues: risky, action: a, human: None });
    assert_eq!(out.audit.irs_ema, out.audit.irs);
    assert!(out.audit.alpha <= rail.config().alpha_rate);
    assert_eq!(out.audit.tick, before.tick() + 1);

    // `reset` is the full restart: back to the prior.
    rail.reset();
    assert_eq!(rail.state().bandit(), &BanditState::new(&rail.config().bandit));
    assert_eq!(rail.state().tick(), 0);
}

#[test]
fn after_begin_episode_the_last_episodes_transients_are_gone() {
    // Two controllers whose bandits are in the same place but whose EMAs differ behave
    // identically once a new episode begins, and differently without it.
    let mut a = rail();
    let mut b = rail();
    let calm = StepInput { cues: CueInputs::clear(5.0), action: Action::new(0.1, 0.1), human: None };
    a.step(&calm);
    // Some OOD risk, below the threshold: the EMA moves, no shield engages.
    let odd = StepInput { cues: CueInputs { ranges: [0.5; N], ..CueInputs::clear(5.0) }, ..calm };
    let out = b.step(&odd);
    assert!(out.audit.irs_ema > 0.0 && out.audit.arm.is_none());
    assert_eq!(a.state().bandit(), b.state().bandit());
    let (mut a_on, mut b_on) = (a.clone(), b.clone());
    a.begin_episode();
    b.begin_episode();
    let risky = CueInputs { threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }), ..CueInputs::clear(10.0) };
    let inp = StepInput { cues: risky, action: Action::new(0.0, 0.5), human: None };
    assert_ne!(a_on.step(&inp).audit.irs_ema, b_on.step(&inp).audit.irs_ema);
    for _ in 0..30 {
        assert_eq!(bits(&a.step(&inp)), bits(&b.step(&inp)));
        assert_eq!(a.feedback(false), b.feedback(false));
    }
}
