//! The simulated human takes over before a collision in a scripted dangerous scene, never
//! in a calm one, with its delay and minimum length, and charges HACO's cost.

use rail_core::Action;
use rail_sim::driving::Danger;
use rail_sim::human::{
    takeover_cost, ChannelInput, DangerModel, FnInput, Handback, HumanConfig, HumanInput, HumanView, Operator,
    SimulatedHuman, TakeoverReason,
};
use rail_sim::math::Pose;
use rail_sim::objects::{ObjectKind, StaticObject};
use rail_sim::{DrivingEnv, Env, Expert, LaneIntent, SimConfig, OBS_DIM};

const SEED: u64 = 1000;
const THROTTLE: Action = Action::new(0.0, 1.0);

fn calm() -> SimConfig {
    SimConfig { traffic_density: 0.0, accident_prob: 0.0, ..SimConfig::default() }
}

/// The ego at 8 m/s on the first straight, a broken-down car 30 m ahead in its lane.
fn dangerous() -> DrivingEnv {
    let mut env = DrivingEnv::new(calm()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    let pose = env.ego().pose;
    env.set_ego(pose, 8.0);
    let car = Pose { pos: pose.offset(30.0, 0.0), heading: pose.heading };
    env.set_objects(vec![StaticObject::new(ObjectKind::BrokenDownCar, car, env.ego_location().lane)]);
    env
}

/// Full throttle alone: the tick whose action hits the car.
fn crash_tick() -> u32 {
    let mut env = dangerous();
    for t in 0..100 {
        let out = env.step_action(THROTTLE, None);
        if out.done() {
            assert!(out.info.crash_object, "ended without the crash: {:?}", out.info);
            return t;
        }
    }
    panic!("full throttle never reached the car");
}

struct Run {
    first_takeover: Option<u32>,
    first_cost: f32,
    expert_at_first: Action,
    reason: Option<TakeoverReason>,
    crashed: bool,
    lengths: Vec<u32>,
}

fn run_with(cfg: HumanConfig, agent: impl Fn(&DrivingEnv) -> Action, mut env: DrivingEnv, ticks: u32) -> Run {
    let mut op = Operator::new(SimulatedHuman::new(cfg).unwrap());
    let mut r = Run {
        first_takeover: None,
        first_cost: 0.0,
        expert_at_first: Action::ZERO,
        reason: None,
        crashed: false,
        lengths: vec![],
    };
    let mut len = 0;
    for t in 0..ticks {
        let a = agent(&env);
        let expert = env.expert_action();
        let d = op.observe(&env, a);
        if d.takeover {
            assert_eq!(d.action, Some(expert), "the simulated human drives like the expert");
            len += 1;
        } else if len > 0 {
            r.lengths.push(len);
            len = 0;
        }
        if d.first_step && r.first_takeover.is_none() {
            r.first_takeover = Some(t);
            r.first_cost = d.cost;
            r.expert_at_first = expert;
            r.reason = d.reason;
        }
        let out = env.step_action(d.action.unwrap_or(a), None);
        if out.info.crash() || out.info.out_of_road {
            r.crashed = true;
        }
        if out.done() {
            break;
        }
    }
    if len > 0 {
        r.lengths.push(len);
    }
    assert_eq!(op.stats().takeovers as usize, r.lengths.len());
    assert_eq!(op.stats().takeover_steps, r.lengths.iter().sum::<u32>());
    r
}

#[test]
fn takes_over_before_the_collision_and_avoids_it() {
    let crash = crash_tick();
    let danger_only = HumanConfig { deviation_threshold: f32::INFINITY, ..HumanConfig::legacy() };
    let configs = [
        ("default", HumanConfig::legacy()),
        ("danger only, expert offset", danger_only),
        ("danger only, held action", HumanConfig { danger_model: DangerModel::HeldAction, ..danger_only }),
    ];
    for (name, cfg) in configs {
        let r = run_with(cfg, |_| THROTTLE, dangerous(), 150);
        let t = r.first_takeover.unwrap_or_else(|| panic!("{name}: no takeover"));
        assert!(t < crash, "{name}: takeover at {t}, crash at {crash}");
        assert!(!r.crashed, "{name}: crashed anyway (takeover at {t})");
        // HACO's cost at the first step, by hand: 1 - cos((0, 1), expert).
        let e = r.expert_at_first;
        let by_hand = 1.0 - e.accel / (e.steer * e.steer + e.accel * e.accel).sqrt();
        assert!((r.first_cost - by_hand).abs() < 1e-5, "{name}: cost {} vs {by_hand}", r.first_cost);
        assert_eq!(r.first_cost, takeover_cost(THROTTLE, e));
        if cfg.deviation_threshold.is_infinite() {
            assert_eq!(r.reason, Some(TakeoverReason::Danger(Danger::CrashObject)), "{name}");
        }
    }
}

#[test]
fn never_takes_over_in_calm_scenes() {
    // An agent a little off the expert (so the trust radius does not short-cut the
    // predictor): slightly gentler on the pedal and a touch of steering.
    let agent = |e: &DrivingEnv| {
        let x = e.expert_action();
        Action::new(x.steer + 0.03, x.accel - 0.1).saturate()
    };
    for seed in [1000, 1001, 1002] {
        let mut env = DrivingEnv::new(calm()).unwrap();
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(seed, &mut obs);
        let r = run_with(HumanConfig::legacy(), agent, env, 1000);
        assert_eq!(r.first_takeover, None, "scene {seed}: takeover ({:?})", r.reason);
        assert!(!r.crashed, "scene {seed}: the calm drive crashed");
    }
}

#[test]
fn reacts_after_the_delay_and_holds_for_the_minimum() {
    for delay in [0u32, 3] {
        let cfg = HumanConfig {
            deviation_threshold: f32::INFINITY,
            danger_model: DangerModel::HeldAction,
            reaction_delay_steps: delay,
            min_takeover_steps: 25,
            handback: Handback::AfterMinimum,
            ..HumanConfig::legacy()
        };
        // The first tick the trigger holds, from the pure predicate.
        let probe = SimulatedHuman::new(cfg).unwrap();
        let mut env = dangerous();
        let mut t0 = None;
        for t in 0..100 {
            if probe.trigger(&env, THROTTLE, env.expert_action()).is_some() {
                t0 = Some(t);
                break;
            }
            env.step_action(THROTTLE, None);
        }
        let t0 = t0.expect("the scene never became dangerous");
        let r = run_with(cfg, |_| THROTTLE, dangerous(), 150);
        assert_eq!(r.first_takeover, Some(t0 + delay), "delay {delay}");
        assert_eq!(r.lengths[0], 25, "the first takeover lasts exactly the minimum");
    }
}

#[test]
fn hands_back_once_safe_after_the_minimum() {
    // The agent floors it until the human takes over, then drives like the expert: the
    // human hands back at the first tick after the minimum.
    let cfg = HumanConfig { min_takeover_steps: 12, handback: Handback::WhenSafe, ..HumanConfig::legacy() };
    let mut taken = false;
    let mut op = Operator::new(SimulatedHuman::new(cfg).unwrap());
    let mut env = dangerous();
    let mut lengths = vec![0u32];
    for _ in 0..150 {
        let a = if taken { env.expert_action() } else { THROTTLE };
        let d = op.observe(&env, a);
        if d.takeover {
            taken = true;
            *lengths.last_mut().unwrap() += 1;
        } else if *lengths.last().unwrap() > 0 {
            lengths.push(0);
        }
        if env.step_action(d.action.unwrap_or(a), None).done() {
            break;
        }
    }
    assert_eq!(lengths[0], 12);
    assert_eq!(op.stats().takeovers, 1, "{lengths:?}");
}

#[test]
fn a_real_operator_plugs_into_the_same_port() {
    // A scripted "keyboard": brakes on ticks 5..10 and 20..22.
    let keyboard = FnInput(|v: &HumanView<'_>| {
        ((5..10).contains(&v.tick) || (20..22).contains(&v.tick)).then_some(Action::new(0.0, -1.0))
    });
    fn drive<H: HumanInput>(op: &mut Operator<H>, env: &mut DrivingEnv) -> Vec<f32> {
        let mut costs = vec![];
        for _ in 0..30 {
            let d = op.observe(env, THROTTLE);
            if d.first_step {
                costs.push(d.cost);
            }
            env.step_action(d.action.unwrap_or(THROTTLE), None);
        }
        costs
    }
    let mut env = DrivingEnv::new(calm()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    let mut op: Operator<Box<dyn HumanInput>> = Operator::new(Box::new(keyboard));
    let costs = drive(&mut op, &mut env);
    // Opposite of the agent's full throttle: cos = -1, cost 2, twice.
    assert_eq!(costs, vec![2.0, 2.0]);
    let s = op.stats();
    assert_eq!((s.takeovers, s.takeover_steps), (2, 7));
    assert!((s.total_cost - 4.0).abs() < 1e-9);
    // A threaded source: the latest message wins, a dropped sender releases control.
    let (chan, tx) = ChannelInput::new();
    let mut op = Operator::new(chan);
    env.reset(SEED, &mut obs);
    tx.send(Some(Action::new(0.5, 0.0))).unwrap();
    tx.send(Some(Action::new(0.0, -1.0))).unwrap();
    let d = op.observe(&env, THROTTLE);
    assert_eq!(d.action, Some(Action::new(0.0, -1.0)));
    assert!(d.first_step && d.cost == 2.0);
    assert!(!op.observe(&env, THROTTLE).first_step);
    tx.send(None).unwrap();
    assert!(!op.observe(&env, THROTTLE).takeover);
    tx.send(Some(Action::new(1.0, 0.0))).unwrap();
    drop(tx);
    assert!(!op.observe(&env, THROTTLE).takeover);
    // The simulated human goes through the very same function.
    env.reset(SEED, &mut obs);
    let mut sim = Operator::new(SimulatedHuman::new(HumanConfig::legacy()).unwrap());
    drive(&mut sim, &mut env);
}

// ---- The density rule (the default) ----

use rail_sim::human::{JudgedAction, MotionChannel, MotionConfig, TakeoverRule};

/// The calm scene after `ticks` expert ticks.
fn calm_after(ticks: u32) -> DrivingEnv {
    let mut env = DrivingEnv::new(calm()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    for _ in 0..ticks {
        let a = env.expert_action();
        env.step_action(a, None);
    }
    env
}

#[test]
fn density_rule_is_the_default_and_legacy_keeps_the_old_values() {
    let d = HumanConfig::default();
    assert_eq!(d.rule, TakeoverRule::Density);
    assert_eq!((d.free_level, d.judge), (0.95, JudgedAction::Proposed));
    assert_eq!((d.reaction_delay_steps, d.min_takeover_steps, d.handback), (0, 1, Handback::WhenSafe));
    assert_eq!((d.expert_policy.steer_std, d.expert_policy.accel_std), (0.1365, 0.4583));
    // The rule that was the default, value by value.
    let l = HumanConfig::legacy();
    assert_eq!(l.rule, TakeoverRule::Legacy);
    assert_eq!((l.danger_horizon_steps, l.danger_model), (15, DangerModel::ExpertOffset));
    assert_eq!((l.deviation_threshold, l.deviation_patience_steps, l.trust_radius), (0.4, 3, 0.05));
    assert_eq!((l.reaction_delay_steps, l.min_takeover_steps, l.handback), (2, 20, Handback::WhenSafe));
}

#[test]
fn density_rule_judges_hand_chosen_actions() {
    let env = calm_after(20);
    let e = env.expert_action();
    // Density alone: no look-ahead, and the motion trigger has seen nothing yet.
    let cfg = HumanConfig { danger_horizon_steps: 0, ..HumanConfig::default() };
    let h = SimulatedHuman::new(cfg).unwrap();
    // Stay inside the box so clipping plays no part.
    let da = if e.accel > 0.0 { -1.0 } else { 1.0 };
    let off = |s: f32, a: f32| Action::new(e.steer + s, e.accel + da * a);
    assert!(e.steer.abs() < 0.3, "the straight needs little steering: {e:?}");
    // Threshold 0.05 against the peak 1 / (2 pi 0.1365 0.4583) = 2.5442: Mahalanobis
    // radius^2 = 2 ln(2.5442 / 0.05) = 7.857, i.e. a pure steering offset of 0.3827.
    assert_eq!(h.trigger(&env, e, e), None);
    assert_eq!(h.trigger(&env, off(0.38, 0.0), e), None);
    assert_eq!(h.trigger(&env, off(-0.38, 0.0), e), None);
    assert_eq!(h.trigger(&env, off(0.39, 0.0), e), Some(TakeoverReason::Density));
    // (0.3 / 0.1365)^2 + (0.5 / 0.4583)^2 = 6.02 passes; with 0.8 on the pedal, 7.88 does not.
    assert_eq!(h.trigger(&env, off(0.3, 0.5), e), None);
    assert_eq!(h.trigger(&env, off(0.3, 0.8), e), Some(TakeoverReason::Density));
    // free_level 0.99: radius^2 = 2 ln(2.5442 / 0.01) = 11.08, steering up to 0.4544.
    let loose = SimulatedHuman::new(HumanConfig { free_level: 0.99, ..cfg }).unwrap();
    assert_eq!(loose.trigger(&env, off(0.45, 0.0), e), None);
    assert_eq!(loose.trigger(&env, off(0.46, 0.0), e), Some(TakeoverReason::Density));
    // free_level 1: the threshold is 0 and nothing is unlikely enough.
    let never = SimulatedHuman::new(HumanConfig { free_level: 1.0, ..cfg }).unwrap();
    assert_eq!(never.trigger(&env, Action::new(-e.steer.signum(), -e.accel.signum()), e), None);
}

#[test]
fn the_mean_option_judges_the_intent_not_the_sample() {
    let env = calm_after(20);
    let e = env.expert_action();
    let noisy = Action::new(e.steer + 0.6, e.accel);
    for (judge, mean, takes_over) in [
        (JudgedAction::Proposed, Some(e), true),
        (JudgedAction::Mean, Some(e), false),
        // No mean given: the proposed action is judged.
        (JudgedAction::Mean, None, true),
    ] {
        let cfg = HumanConfig { judge, danger_horizon_steps: 0, ..HumanConfig::default() };
        let mut op = Operator::new(SimulatedHuman::new(cfg).unwrap());
        let d = op.observe_with_mean(&env, noisy, mean);
        assert_eq!(d.takeover, takes_over, "{judge:?} with mean {mean:?}");
    }
    // The look-ahead still continues what would execute: an agent whose intent is the
    // expert's but whose sample floors it at the broken-down car is stopped in time.
    let crash = crash_tick();
    // (The motion trigger is off: the agent's straight wheel against the plan would fire
    // it first.)
    let motion = MotionConfig { enabled: false, ..MotionConfig::default() };
    let cfg = HumanConfig { judge: JudgedAction::Mean, motion, ..HumanConfig::default() };
    let mut op = Operator::new(SimulatedHuman::new(cfg).unwrap());
    let mut env = dangerous();
    let mut first = None;
    for t in 0..150 {
        let d = op.observe_with_mean(&env, THROTTLE, Some(env.expert_action()));
        if d.first_step && first.is_none() {
            first = Some((t, d.reason));
        }
        let out = env.step_action(d.action.unwrap_or(THROTTLE), None);
        assert!(!out.info.crash(), "crashed at {t}");
        if out.done() {
            break;
        }
    }
    let (t, reason) = first.expect("a takeover");
    assert!(t < crash && matches!(reason, Some(TakeoverReason::Danger(_))), "{t} {reason:?}");
}

#[test]
fn switches_at_once_and_hands_back_the_first_tick_the_action_passes() {
    // The agent drives like the expert except on ticks 30..33, where it steers 0.6 off.
    let mut env = calm_after(0);
    let mut op = Operator::new(SimulatedHuman::new(HumanConfig::default()).unwrap());
    let mut driven = vec![];
    for t in 0..60u32 {
        let e = env.expert_action();
        let a = if (30..33).contains(&t) { Action::new(e.steer + 0.6, e.accel) } else { e };
        let d = op.observe(&env, a);
        if d.takeover {
            driven.push(t);
            assert_eq!(d.action, Some(e));
            assert_eq!(d.reason, Some(TakeoverReason::Density));
            assert_eq!(d.first_step, t == 30);
        }
        env.step_action(d.action.unwrap_or(a), None);
    }
    assert_eq!(driven, vec![30, 31, 32], "no reaction delay, no minimum hold");
    let s = op.stats();
    assert_eq!((s.takeovers, s.takeover_steps), (1, 3));
    assert_eq!((s.takeovers_by_reason.density, s.steps_by_reason.density), (1, 3));
    assert_eq!(s.takeovers_by_reason.total(), 1);
    assert_eq!(s.steps_by_reason.total(), 3);
}

/// The agent commands the expert's action; from tick `on` to `off` the actuator adds
/// `fault` to the steering of whatever executes (the human's action too). Returns the
/// ticks the human drove, the reasons, and the largest yaw-rate gap between the
/// vehicle and the command it was given.
fn actuator_fault(cfg: HumanConfig, on: u32, off: u32, fault: f32) -> (Vec<u32>, Vec<TakeoverReason>, f64) {
    let mut env = calm_after(0);
    let mut op = Operator::new(SimulatedHuman::new(cfg).unwrap());
    let (mut driven, mut reasons, mut gap) = (vec![], vec![], 0.0f64);
    for t in 0..off + 40 {
        let a = env.expert_action();
        let d = op.observe(&env, a);
        if d.takeover {
            driven.push(t);
        }
        if d.first_step {
            reasons.push(d.reason.unwrap());
        }
        let mut u = d.action.unwrap_or(a);
        if (on..off).contains(&t) {
            u = Action::new(u.steer + fault, u.accel).saturate();
        }
        let commanded = d.action.unwrap_or(a);
        let out = env.step_action(u, None);
        // The yaw rate the command alone would have given (up to the step's change of
        // speed, which the bicycle averages).
        let p = env.params();
        let tan = libm::tan(commanded.saturate().steer as f64 * p.max_steer);
        let beta = libm::atan(p.lr * tan / p.wheelbase());
        gap = gap.max((env.ego().yaw_rate - env.ego().speed * libm::cos(beta) * tan / p.wheelbase()).abs());
        if out.done() {
            break;
        }
    }
    let s = op.stats();
    assert_eq!(s.takeovers as usize, reasons.len());
    assert_eq!(
        s.takeovers_by_reason.motion as usize,
        reasons.iter().filter(|r| matches!(r, TakeoverReason::Motion(_))).count()
    );
    (driven, reasons, gap)
}

#[test]
fn motion_trigger_catches_an_actuator_fault_the_command_does_not_show() {
    let (on, off) = (40, 70);
    // The command is the expert's, so density and danger (trust radius) see nothing.
    let blind =
        HumanConfig { motion: MotionConfig { enabled: false, ..MotionConfig::default() }, ..HumanConfig::default() };
    let (driven, _, gap) = actuator_fault(blind, on, off, 0.5);
    assert!(driven.is_empty(), "without the motion trigger the fault goes unseen: {driven:?}");
    assert!(gap > 0.3, "the vehicle does not do what it is told: {gap} rad/s");
    // With it: the yaw rate leaves the plan's within two ticks (0.25-weighted average of
    // an error of ~0.6 rad/s crosses 0.25 rad/s at the second tick).
    let (driven, reasons, _) = actuator_fault(HumanConfig::default(), on, off, 0.5);
    let first = *driven.first().expect("the human takes over");
    assert!((on + 1..=on + 3).contains(&first), "takeover at {first}, fault from {on}");
    assert!(matches!(reasons[0], TakeoverReason::Motion(MotionChannel::YawRate)), "{reasons:?}");
    assert!(reasons.iter().all(|r| matches!(r, TakeoverReason::Motion(_))), "{reasons:?}");
    // The human drives while the fault lasts and hands back once it is gone.
    let last = *driven.last().unwrap();
    assert!(last >= off - 1 && last < off + 30, "last human tick {last}, fault over at {off}");
    // No fault, no takeover.
    let (driven, _, gap) = actuator_fault(HumanConfig::default(), on, on, 0.5);
    assert!(driven.is_empty() && gap < 0.05, "{driven:?} {gap}");
}

#[test]
fn new_fields_are_validated_by_name() {
    let bad = [
        ("free_level", HumanConfig { free_level: 1.5, ..HumanConfig::default() }),
        ("free_level", HumanConfig { free_level: f32::NAN, ..HumanConfig::default() }),
        (
            "expert_policy.steer_std",
            HumanConfig {
                expert_policy: rail_sim::ExpertPolicyConfig { steer_std: 0.0, ..Default::default() },
                ..HumanConfig::default()
            },
        ),
        (
            "motion.lane_offset",
            HumanConfig { motion: MotionConfig { lane_offset: -1.0, ..Default::default() }, ..HumanConfig::default() },
        ),
        (
            "motion.yaw_rate_smoothing",
            HumanConfig {
                motion: MotionConfig { yaw_rate_smoothing: 0.0, ..Default::default() },
                ..HumanConfig::default()
            },
        ),
        (
            "motion.accel_error",
            HumanConfig {
                motion: MotionConfig { accel_error: Some(0.0), ..Default::default() },
                ..HumanConfig::default()
            },
        ),
        (
            "motion.accel_smoothing",
            HumanConfig {
                motion: MotionConfig { accel_smoothing: 1.5, ..Default::default() },
                ..HumanConfig::default()
            },
        ),
        (
            "motion.min_speed",
            HumanConfig {
                motion: MotionConfig { min_speed: f32::INFINITY, ..Default::default() },
                ..HumanConfig::default()
            },
        ),
    ];
    for (field, cfg) in bad {
        let e = SimulatedHuman::new(cfg).unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.to_string().contains(field));
    }
    assert!(HumanConfig::legacy().validate().is_ok());
}

#[test]
fn the_expert_itself_is_never_taken_over() {
    // The test scenes where the motion trigger once took over from the expert driving
    // alone; in 1001 (tick 555) the expert gave a lane change up half way as the lane
    // ahead cleared, and the trigger judged the ego against the lane it was leaving.
    let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    for seed in [1001, 1004, 1016, 1035, 1036, 1047, 1073, 1084] {
        env.reset(seed, &mut obs);
        // With the acceleration channel at a hair's threshold: the expert's car does
        // exactly what its pedal plans, standstill and speed cap included.
        let motion = MotionConfig { accel_error: Some(1e-6), ..MotionConfig::default() };
        let cfg = HumanConfig { motion, ..HumanConfig::default() };
        let mut op = Operator::new(SimulatedHuman::new(cfg).unwrap());
        loop {
            let a = env.expert_action();
            let d = op.observe(&env, a);
            assert!(!d.takeover, "scene {seed}, tick {}: took over from the expert ({:?})", env.steps(), d.reason);
            assert_eq!(op.input().motion_error().accel, 0.0, "scene {seed}, tick {}", env.steps());
            if env.step_action(a, None).done() {
                break;
            }
        }
    }
}

#[test]
fn a_takeover_carries_the_humans_lane_intent() {
    // An agent that holds its lane with the throttle down, in the training world: the
    // human takes over at accident scenes and slow leaders, where its expert changes
    // lanes. Every takeover tick carries the expert's intent of that tick, no other tick
    // carries one, and some carry a change.
    let mut env = DrivingEnv::new(SimConfig::haco()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    let expert = Expert::default();
    let mut op = Operator::new(SimulatedHuman::new(HumanConfig::default()).unwrap());
    let (mut takeovers, mut changes) = (0, 0);
    for seed in 1000..1006 {
        env.reset(seed, &mut obs);
        op.reset();
        loop {
            let d = op.observe(&env, THROTTLE);
            if d.takeover {
                let want = expert.intent(&env);
                assert_eq!(d.intent, Some(want), "scene {seed}, tick {}", env.steps());
                takeovers += 1;
                changes += usize::from(want != LaneIntent::Keep);
            } else {
                assert_eq!(d.intent, None, "scene {seed}, tick {}: intent without a takeover", env.steps());
            }
            if env.step_action(d.action.unwrap_or(THROTTLE), None).done() {
                break;
            }
        }
    }
    assert!(takeovers > 50 && changes > 0, "{takeovers} takeover ticks, {changes} with a lane change");
}

/// From tick 38 of the dangerous scene, where the expert brakes to pass the broken-down
/// car, the agent brakes `offset` less than the expert (more, for a negative offset); the
/// density rule and the look-ahead are off. Returns the first takeover (tick, reason) and
/// the acceleration errors of the ticks before it from tick 38.
fn brakes_off_plan(offset: f32, threshold: f32) -> (Option<(u32, TakeoverReason)>, Vec<f64>) {
    let motion = MotionConfig { accel_error: Some(threshold), ..MotionConfig::default() };
    let cfg = HumanConfig { free_level: 1.0, danger_horizon_steps: 0, motion, ..HumanConfig::default() };
    let mut op = Operator::new(SimulatedHuman::new(cfg).unwrap());
    let mut env = dangerous();
    let mut errors = vec![];
    for t in 0..60 {
        let e = env.expert_action();
        let a = if t >= 38 { Action::new(e.steer, e.accel + offset).saturate() } else { e };
        if t >= 38 && offset > 0.0 {
            // Both pedals stay in the brake range, so every step's error is exactly
            // `offset * max_brake`.
            assert!(a.accel <= 0.0, "tick {t}: {e:?} {a:?}");
        }
        let d = op.observe(&env, a);
        if t >= 38 {
            errors.push(op.input().motion_error().accel);
        }
        if d.first_step {
            return (Some((t, d.reason.unwrap())), errors);
        }
        env.step_action(a, None);
    }
    (None, errors)
}

#[test]
fn accel_channel_takes_over_from_a_car_that_does_not_slow_with_the_plan() {
    // 0.25 less brake is 1 m/s^2 faster than the plan every tick; the 0.25-weighted
    // average after k such steps is 1 - 0.75^k, past 0.8 at k = 6 (0.822): tick 44.
    let (first, errors) = brakes_off_plan(0.25, 0.8);
    assert_eq!(first, Some((44, TakeoverReason::Motion(MotionChannel::Accel))), "{errors:?}");
    assert_eq!(errors.len(), 7);
    for (k, e) in errors.iter().enumerate() {
        let want = 1.0 - 0.75f64.powi(k as i32);
        assert!((e - want).abs() < 1e-9, "tick {}: {e} against {want}", 38 + k);
    }
    // A threshold above the error's limit never fires.
    assert_eq!(brakes_off_plan(0.25, 1.01).0, None);
    // Braking harder than the plan is not judged: the error is negative.
    let (first, errors) = brakes_off_plan(-0.25, 0.01);
    assert_eq!(first, None);
    assert!(errors.iter().all(|&e| e <= 0.0) && errors.iter().any(|&e| e < -0.5), "{errors:?}");
    // On by default at half the full brake.
    assert_eq!(MotionConfig::default().accel_error, Some(2.0));
}
