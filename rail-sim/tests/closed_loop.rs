//! The closed loop against hand-written loops of the same parts: it executes what a
//! layer, a human and an attack say in the documented order, and RAIL's controller
//! advances once per tick.

use rail_core::{Action, Flags, Rail, RailConfig, StepInput};
use rail_sim::attack::{AttackConfig, AttackKind, AttackModel, BurstSchedule, InjectionPoint};
use rail_sim::closed_loop::{ClosedLoop, NoLayer};
use rail_sim::human::{FnInput, HumanView, NoHuman, Operator};
use rail_sim::{DrivingEnv, Env, Scenes, SimConfig, OBS_DIM};

fn env() -> DrivingEnv {
    DrivingEnv::new(SimConfig { horizon: 200, ..SimConfig::default() }).unwrap()
}

fn sloppy(env: &DrivingEnv) -> Action {
    let e = env.expert_action();
    Action::new(e.steer + 0.1, e.accel + 0.2).saturate()
}

/// A scripted operator: drives (the expert's action) on ticks 20..30 and 60..65.
fn script(v: &HumanView<'_>) -> Option<Action> {
    ((20..30).contains(&v.tick) || (60..65).contains(&v.tick)).then(|| v.env.expert_action())
}

#[test]
fn no_layer_no_human_is_the_bare_simulator() {
    let seed = Scenes::test().seed(2);
    let mut lp = ClosedLoop::<NoLayer, NoHuman>::new(env(), NoLayer, None, None);
    let mut bare = env();
    let (mut obs, mut obs_bare) = ([0.0f32; OBS_DIM], [0.0f32; OBS_DIM]);
    lp.begin_episode(seed, &mut obs);
    bare.reset(seed, &mut obs_bare);
    assert_eq!(obs, obs_bare);
    loop {
        let a = sloppy(&lp.env);
        let tick = lp.tick(a, Some(&mut obs));
        let out = bare.step_action(sloppy(&bare), Some(&mut obs_bare));
        assert_eq!((tick.policy, tick.proposed, tick.guarded, tick.executed), (a, a, a, a));
        assert!(!tick.human.takeover && !tick.burst);
        assert_eq!(tick.outcome, out);
        assert_eq!(obs, obs_bare);
        if out.done() {
            break;
        }
    }
}

#[test]
fn rail_ticks_once_per_tick_and_records_the_takeover() {
    let seed = Scenes::test().seed(0);
    let human = Operator::new(FnInput(script));
    let rail: Rail = Rail::new(RailConfig::default()).unwrap();
    let mut lp = ClosedLoop::new(env(), rail.clone(), Some(human), None);
    // The reference: the same parts by hand, the controller stepped once with the
    // human's action whenever the script drives.
    let (mut reference, mut ref_env) = (rail, env());
    let mut obs = [0.0f32; OBS_DIM];
    lp.begin_episode(seed, &mut obs);
    ref_env.reset(seed, &mut obs);
    let mut ticks = 0u32;
    let mut takeovers = 0;
    loop {
        let a = sloppy(&lp.env);
        let tick = lp.tick(a, None);
        ticks += 1;
        let view = HumanView { env: &ref_env, action: Action::ZERO, mean: None, tick: ref_env.steps() };
        let h = script(&view);
        let mut dry = reference.clone();
        let dry_out = dry.step(&StepInput { cues: ref_env.cue_inputs(), action: a, human: None });
        let out = reference.step(&StepInput { cues: ref_env.cue_inputs(), action: a, human: h });
        reference.feedback(h.is_some());
        let ref_step = ref_env.step_action(out.executed, None);

        assert_eq!(lp.layer.state().tick(), ticks, "the controller advances exactly once per tick");
        assert_eq!(tick.audit, out.audit);
        assert_eq!(tick.guarded, dry_out.executed, "the human sees the human-less proposal");
        assert_eq!(tick.executed, out.executed);
        assert_eq!(tick.outcome, ref_step);
        assert_eq!(tick.human.takeover, h.is_some());
        assert_eq!(tick.audit.flags.contains(Flags::HUMAN_OVERRIDE), h.is_some());
        if let Some(h) = h {
            assert_eq!(tick.executed, h.saturate(), "a takeover executes the human's action");
            takeovers += u32::from(tick.human.first_step);
        }
        if tick.outcome.done() {
            break;
        }
    }
    assert!(ticks > 65, "the episode outlived the script ({ticks} ticks)");
    assert_eq!(takeovers, 2);
    assert_eq!(lp.human.as_ref().unwrap().stats().takeover_steps, 15);
    assert_eq!(lp.layer.state().bandit().theta(), reference.state().bandit().theta());
}

#[test]
fn can_injection_hits_before_the_layer_or_at_the_actuator() {
    let seed = Scenes::test().seed(1);
    for point in [InjectionPoint::BeforeSafetyLayer, InjectionPoint::AtActuator] {
        let mut cfg = AttackConfig::of(AttackKind::CanInjection);
        cfg.can.point = point;
        // Short bursts from tick 0, so several fall inside the episode.
        cfg.schedule = BurstSchedule { period: 40, duration: 10, horizon: 200, random_start: false };
        let attack = AttackModel::new(cfg).unwrap();
        let mut lp = ClosedLoop::<NoLayer, NoHuman>::new(env(), NoLayer, None, Some(attack));
        let mut obs = [0.0f32; OBS_DIM];
        lp.begin_episode(seed, &mut obs);
        let (mut burst_ticks, mut hit) = (0, 0);
        loop {
            let a = lp.env.expert_action();
            let tick = lp.tick(a, Some(&mut obs));
            let window = lp.attack.as_ref().unwrap().window_at(tick.t).copied();
            assert_eq!(tick.burst, window.is_some());
            burst_ticks += u32::from(tick.burst);
            match point {
                InjectionPoint::BeforeSafetyLayer => {
                    assert_eq!(tick.guarded, tick.proposed);
                    assert_eq!(tick.executed, tick.proposed);
                    hit += u32::from(tick.proposed != a);
                }
                InjectionPoint::AtActuator => {
                    assert_eq!((tick.proposed, tick.guarded), (a, a));
                    hit += u32::from(tick.executed != a);
                }
            }
            if !tick.burst {
                assert_eq!(tick.executed, a, "no burst, no tampering");
            }
            if tick.outcome.done() {
                break;
            }
        }
        assert!(burst_ticks > 0, "{point:?}: a burst starts within the episode");
        assert!(hit > 0, "{point:?}: the injection changed some action");
    }
}

#[test]
fn a_stale_rail_proposal_is_worked_out_again() {
    use rail_sim::closed_loop::SafetyLayer;
    let mut env = env();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(Scenes::test().seed(0), &mut obs);
    let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
    let mut twin = rail.clone();
    let a = Action::new(0.2, 0.1);
    let (_, p) = SafetyLayer::propose(&mut rail, &env, a);
    let first = SafetyLayer::commit(&mut rail, p, None);
    // Committing the same proposal again: stale, so it is a fresh tick from its inputs.
    let second = SafetyLayer::commit(&mut rail, p, Some(Action::new(0.0, -1.0)));
    let input = StepInput { cues: env.cue_inputs(), action: a, human: None };
    let r1 = twin.step(&input);
    let r2 = twin.step(&StepInput { human: Some(Action::new(0.0, -1.0)), ..input });
    assert_eq!(first, (r1.executed, r1.audit));
    assert_eq!(second, (r2.executed, r2.audit));
    assert_eq!(rail.state().tick(), 2);
}
