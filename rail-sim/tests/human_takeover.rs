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
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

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
    let danger_only = HumanConfig { deviation_threshold: f32::INFINITY, ..HumanConfig::default() };
    let configs = [
        ("default", HumanConfig::default()),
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
        let r = run_with(HumanConfig::default(), agent, env, 1000);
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
            ..HumanConfig::default()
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
    let cfg = HumanConfig { min_takeover_steps: 12, handback: Handback::WhenSafe, ..HumanConfig::default() };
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
    let mut sim = Operator::new(SimulatedHuman::new(HumanConfig::default()).unwrap());
    drive(&mut sim, &mut env);
}
