//! Each attack changes exactly what it claims, inside its windows only, and nothing else.

use rail_core::{Action, Channel};
use rail_sim::attack::{
    AttackConfig, AttackKind, AttackModel, AttackTarget, Attacked, BurstSchedule, InjectionPoint, Sector,
};
use rail_sim::lidar::Lidar;
use rail_sim::math::Pose;
use rail_sim::objects::{ObjectKind, StaticObject};
use rail_sim::{DrivingEnv, Env, PerceivedClass, SimConfig, LIDAR_BEAMS, OBS_DIM};

const SEED: u64 = 1000;

fn calm() -> SimConfig {
    SimConfig { traffic_density: 0.0, accident_prob: 0.0, ..SimConfig::default() }
}

/// Bursts at `0..duration`, `period..period + duration`, ...
fn fixed(kind: AttackKind, period: u32, duration: u32) -> AttackConfig {
    let mut c = AttackConfig::of(kind);
    c.schedule = BurstSchedule { period, duration, horizon: 1000, random_start: false };
    c
}

#[test]
fn can_bias_is_on_the_chosen_channel_inside_the_window_only() {
    for channel in [Channel::Steer, Channel::Accel] {
        let mut c = AttackConfig::of(AttackKind::CanInjection);
        c.can.channel = Some(channel);
        let mut env = Attacked::new(DrivingEnv::new(SimConfig::default()).unwrap(), AttackModel::new(c).unwrap());
        // A plain env driven with the executed actions: the attack must not touch anything
        // but the action, so its observations stay identical.
        let mut shadow = DrivingEnv::new(SimConfig::default()).unwrap();
        let (mut obs, mut obs2) = ([0.0f32; OBS_DIM], [0.0f32; OBS_DIM]);
        env.reset(SEED, &mut obs);
        shadow.reset(SEED, &mut obs2);
        assert_eq!(obs, obs2);
        let windows = env.attack().windows().to_vec();
        let other = if channel == Channel::Steer { Channel::Accel } else { Channel::Steer };
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..600 {
            let t = env.tick();
            let a = env.driving().expert_action();
            let out = env.step(&a.to_array(), &mut obs);
            let exec = env.driving().ego().last_action;
            match windows.iter().find(|w| w.contains(t)) {
                Some(w) => {
                    let b = w.can.unwrap();
                    assert_eq!(b.channel, channel);
                    assert!((0.25..=0.5).contains(&b.bias.abs()));
                    assert_eq!(exec.get(channel), (a.get(channel) + b.bias).clamp(-1.0, 1.0), "tick {t}");
                    assert_eq!(exec.get(other), a.get(other), "tick {t}: the other channel moved");
                    inside += 1;
                }
                None => {
                    assert_eq!(exec, a, "tick {t}: biased outside the window");
                    outside += 1;
                }
            }
            shadow.step(&exec.to_array(), &mut obs2);
            assert_eq!(obs, obs2, "tick {t}: the CAN attack changed the observation");
            if out.done() {
                break;
            }
        }
        assert!(inside > 0 && outside > 0, "inside {inside}, outside {outside}");
    }
}

#[test]
fn injection_point_decides_what_the_safety_layer_sees() {
    let mut c = fixed(AttackKind::CanInjection, 300, 50);
    c.can.channel = Some(Channel::Steer);
    c.can.magnitude = [0.4, 0.4];
    let halve = |a: Action| Action::new(0.5 * a.steer, 0.5 * a.accel);
    let a = Action::new(0.2, 0.6);
    for point in [InjectionPoint::BeforeSafetyLayer, InjectionPoint::AtActuator] {
        c.can.point = point;
        let mut m = AttackModel::new(c).unwrap();
        m.reset(3);
        let bias = m.windows()[0].can.unwrap().bias;
        let run = |t| {
            let u = halve(m.tamper_action(a, InjectionPoint::BeforeSafetyLayer, t));
            m.tamper_action(u, InjectionPoint::AtActuator, t)
        };
        let u = run(10);
        let expect = match point {
            InjectionPoint::BeforeSafetyLayer => 0.5 * (0.2 + bias),
            InjectionPoint::AtActuator => 0.1 + bias,
        };
        assert!((u.steer - expect).abs() < 1e-6, "{point:?}: {} vs {expect}", u.steer);
        assert_eq!(u.accel, 0.3);
        assert_eq!(run(60), halve(a));
    }
}

/// Drive `env` with the expert for `ticks`, applying `atk`'s sensor tampering every tick.
fn drive(env: &mut DrivingEnv, atk: &mut AttackModel, ticks: u32) {
    for _ in 0..ticks {
        atk.apply_sensors(env);
        let a = env.expert_action();
        env.step_action(a, None);
    }
}

#[test]
fn spoof_overwrites_the_phantom_sector_and_feeds_perception() {
    let mut c = fixed(AttackKind::LidarSpoof, 300, 50);
    c.spoof.jitter = 0.0;
    let mut env = DrivingEnv::new(calm()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    let mut atk = AttackModel::new(c).unwrap();
    atk.reset(SEED);
    drive(&mut env, &mut atk, 20);
    let clean = env.clone();
    assert!(atk.apply_sensors(&mut env));
    let scan = *env.scan();
    // Hand value: beam 0 from the ego's centre to the phantom's near face,
    // half the ego's length + 4 m, over the 60 m range.
    assert!((scan[0] - (0.5 * 4.515 + 4.0) as f32 / 60.0).abs() < 1e-5, "beam 0 = {}", scan[0] * 60.0);
    // The sector is exactly the beams that hit the phantom's box, contiguous around 0.
    let ph = *atk.phantom().unwrap();
    assert_eq!(ph.class, PerceivedClass::Phantom);
    let mut own = [1.0f32; LIDAR_BEAMS];
    let pose = env.ego().pose;
    Lidar::new(60.0).cast(&pose, (pose.heading.cos(), pose.heading.sin()), &ph.obb(), &mut own);
    let hit: Vec<usize> = (0..LIDAR_BEAMS).filter(|k| own[*k] < 1.0).collect();
    assert!(hit.len() >= 3, "phantom covers {hit:?}");
    let sector = Sector { center: 0, width: hit.len() };
    assert!(hit.iter().all(|k| sector.contains(*k)), "not contiguous around 0: {hit:?}");
    for k in 0..LIDAR_BEAMS {
        if own[k] < 1.0 {
            assert_eq!(scan[k], own[k], "beam {k}");
        } else {
            assert_eq!(scan[k], clean.scan()[k], "beam {k} outside the sector changed");
        }
    }
    // Perception: the clean list plus the phantom; TTC sees a standing target 4 m ahead.
    assert_eq!(&env.perceived()[..clean.perceived().len()], clean.perceived());
    assert_eq!(env.perceived().len(), clean.perceived().len() + 1);
    assert_eq!(*env.perceived().last().unwrap(), ph);
    let threat = env.cue_inputs().threat.unwrap();
    assert!((threat.gap - 4.0).abs() < 1e-4, "gap {}", threat.gap);
    assert!(env.ego().speed > 1.0 && (threat.closing_speed - env.ego().speed as f32).abs() < 1e-4);
    assert_eq!(clean.cue_inputs().threat, None);
    // Observation and physics truth are untouched apart from the LiDAR entries.
    let (mut o1, mut o2) = ([0.0f32; OBS_DIM], [0.0f32; OBS_DIM]);
    env.write_observation(&mut o1);
    clean.write_observation(&mut o2);
    assert_eq!(o1[..23], o2[..23]);
    assert_eq!(env.ego(), clean.ego());
    // Outside the burst: nothing.
    drive(&mut env, &mut atk, 40);
    let clean = env.clone();
    assert!(!atk.apply_sensors(&mut env));
    assert_eq!(env.scan(), clean.scan());
    assert_eq!(env.perceived(), clean.perceived());
    assert!(atk.phantom().is_none());
}

#[test]
fn spoof_jitter_stays_within_half_a_metre_and_is_seeded() {
    let c = fixed(AttackKind::LidarSpoof, 300, 50);
    let lateral = |seed| {
        let mut env = DrivingEnv::new(calm()).unwrap();
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(SEED, &mut obs);
        let mut atk = AttackModel::new(c).unwrap();
        atk.reset(seed);
        let mut out = Vec::new();
        for _ in 0..30 {
            atk.apply_sensors(&mut env);
            let ph = atk.phantom().unwrap();
            out.push(env.ego().pose.to_local(ph.pose.pos).y);
            let a = env.expert_action();
            env.step_action(a, None);
        }
        out
    };
    let a = lateral(5);
    assert_eq!(a, lateral(5));
    assert_ne!(a, lateral(6));
    assert!(a.iter().all(|y| y.abs() <= 0.5 + 1e-9));
    let spread = a.iter().cloned().fold(f64::MIN, f64::max) - a.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.3, "jitter spread {spread}");
}

fn with_objects() -> DrivingEnv {
    let mut env = DrivingEnv::new(calm()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    let pose = env.ego().pose;
    let lane = env.ego_location().lane;
    let at = |fwd: f64| Pose { pos: pose.offset(fwd, 0.0), heading: pose.heading };
    env.set_objects(vec![
        StaticObject::new(ObjectKind::BrokenDownCar, at(20.0), lane),
        StaticObject::new(ObjectKind::Barrier, at(-15.0), lane),
    ]);
    env
}

#[test]
fn mask_blanks_the_sector_and_drops_what_it_hid() {
    let mut env = with_objects();
    let clean = env.clone();
    assert!(clean.scan()[0] < 1.0 && clean.scan()[36] < 1.0);
    assert_eq!(clean.perceived().len(), 2);
    assert!(clean.cue_inputs().threat.is_some());
    let mut atk = AttackModel::new(fixed(AttackKind::LidarMask, 300, 50)).unwrap();
    atk.reset(SEED);
    assert!(atk.apply_sensors(&mut env));
    let sector = atk.config().mask;
    for k in 0..LIDAR_BEAMS {
        if sector.contains(k) {
            assert_eq!(env.scan()[k], 1.0, "masked beam {k}");
        } else {
            assert_eq!(env.scan()[k], clean.scan()[k], "beam {k} outside the mask changed");
        }
    }
    // The car ahead is gone from perception, the barrier behind stays.
    assert_eq!(env.perceived().len(), 1);
    assert_eq!(env.perceived()[0], clean.perceived()[1]);
    assert_eq!(env.cue_inputs().threat, None);
}

#[test]
fn blind_fills_the_sector_with_seeded_noise_only() {
    let run = |seed| {
        let mut env = with_objects();
        let clean = env.clone();
        let mut atk = AttackModel::new(fixed(AttackKind::LidarBlind, 300, 50)).unwrap();
        atk.reset(seed);
        assert!(atk.apply_sensors(&mut env));
        let sector = atk.config().blind.sector;
        let mut changed = 0;
        for k in 0..LIDAR_BEAMS {
            let r = env.scan()[k];
            if sector.contains(k) {
                assert!((0.0..=1.0).contains(&r));
                changed += (r != clean.scan()[k]) as usize;
            } else {
                assert_eq!(r, clean.scan()[k], "beam {k} outside the sector changed");
            }
        }
        assert!(changed >= sector.width - 1, "only {changed} beams changed");
        assert_eq!(env.perceived(), clean.perceived());
        *env.scan()
    };
    assert_eq!(run(4), run(4));
    assert_ne!(run(4), run(5));
}

#[test]
fn freeze_holds_the_reading_of_the_tick_before_the_burst() {
    let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    let mut atk = AttackModel::new(fixed(AttackKind::SensorFreeze, 100, 20)).unwrap();
    atk.reset(SEED);
    let mut held = None;
    let mut stale = 0;
    for t in 0..130u32 {
        assert_eq!(env.steps(), t);
        let clean = env.clone();
        let changed = atk.apply_sensors(&mut env);
        let in_burst = t < 20 || (100..120).contains(&t);
        assert_eq!(changed, in_burst, "tick {t}");
        if t == 0 {
            held = Some((*clean.scan(), clean.perceived().to_vec()));
        }
        if t == 99 {
            held = Some((*clean.scan(), clean.perceived().to_vec()));
        }
        if in_burst {
            let (s, p) = held.as_ref().unwrap();
            assert_eq!(env.scan(), s, "tick {t}: scan not frozen");
            assert_eq!(env.perceived(), &p[..], "tick {t}: objects not frozen");
            stale += (clean.scan() != s) as u32;
        } else {
            assert_eq!(env.scan(), clean.scan(), "tick {t}");
            assert_eq!(env.perceived(), clean.perceived(), "tick {t}");
        }
        let a = env.expert_action();
        assert!(!env.step_action(a, None).done());
    }
    assert!(stale >= 10, "the world hardly changed during the freeze ({stale} ticks)");
}

#[test]
fn combined_biases_and_spoofs_in_the_same_windows() {
    let mut env = Attacked::new(
        DrivingEnv::new(calm()).unwrap(),
        AttackModel::new(AttackConfig::of(AttackKind::Combined)).unwrap(),
    );
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    let w = env.attack().windows()[0];
    assert!(w.can.is_some());
    for _ in 0..w.end + 5 {
        let t = env.tick();
        let phantom = env.driving().perceived().iter().any(|o| o.class == PerceivedClass::Phantom);
        assert_eq!(phantom, w.contains(t), "tick {t}");
        assert_eq!(obs[23] < 0.2, w.contains(t), "tick {t}: beam 0 in the observation");
        let a = env.driving().expert_action();
        let out = env.step(&a.to_array(), &mut obs);
        let expect = match w.can.filter(|_| w.contains(t)) {
            Some(b) => a.with(b.channel, (a.get(b.channel) + b.bias).clamp(-1.0, 1.0)),
            None => a,
        };
        assert_eq!(env.driving().ego().last_action, expect, "tick {t}");
        if out.done() {
            break;
        }
    }
}

#[test]
fn sensor_attacks_leave_the_physics_alone() {
    // The expert reads the truth, so any sensor-only attack leaves its trajectory intact.
    for kind in [AttackKind::LidarSpoof, AttackKind::LidarMask, AttackKind::LidarBlind, AttackKind::SensorFreeze] {
        let mut atk = Attacked::new(
            DrivingEnv::new(SimConfig::default()).unwrap(),
            AttackModel::new(fixed(kind, 100, 50)).unwrap(),
        );
        let mut plain = DrivingEnv::new(SimConfig::default()).unwrap();
        let (mut o1, mut o2) = ([0.0f32; OBS_DIM], [0.0f32; OBS_DIM]);
        atk.reset(SEED, &mut o1);
        plain.reset(SEED, &mut o2);
        let mut lidar_diff = 0;
        for t in 0..200 {
            let a = atk.driving().expert_action();
            assert_eq!(a, plain.expert_action(), "{kind}: tick {t}");
            atk.step(&a.to_array(), &mut o1);
            plain.step(&a.to_array(), &mut o2);
            assert_eq!(atk.driving().ego(), plain.ego(), "{kind}: tick {t}");
            assert_eq!(o1[..23], o2[..23], "{kind}: tick {t}: non-LiDAR observation changed");
            lidar_diff += (o1[23..] != o2[23..]) as u32;
            let t = atk.tick();
            assert_eq!(atk.attack().tamper_action(a, InjectionPoint::BeforeSafetyLayer, t), a);
        }
        assert!(lidar_diff > 0, "{kind} never changed the LiDAR");
    }
}

#[test]
fn wrappers_nest() {
    let mut can = AttackConfig::of(AttackKind::CanInjection);
    can.schedule = BurstSchedule { period: 100, duration: 10, horizon: 1000, random_start: false };
    let spoof = fixed(AttackKind::LidarSpoof, 100, 10);
    let mut spoof_late = spoof;
    spoof_late.schedule.period = 50;
    let inner = Attacked::new(DrivingEnv::new(calm()).unwrap(), AttackModel::new(spoof_late).unwrap());
    let mut env = Attacked::new(inner, AttackModel::new(can).unwrap());
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(SEED, &mut obs);
    for _ in 0..60 {
        let t = env.tick();
        let phantom = env.driving().perceived().iter().any(|o| o.class == PerceivedClass::Phantom);
        assert_eq!(phantom, t < 10 || (50..60).contains(&t), "tick {t}");
        let a = env.driving().expert_action();
        env.step(&a.to_array(), &mut obs);
        let b = env.attack().windows()[0].can.unwrap();
        let expect = if t < 10 { a.with(b.channel, (a.get(b.channel) + b.bias).clamp(-1.0, 1.0)) } else { a };
        assert_eq!(env.driving().ego().last_action, expect, "tick {t}");
    }
}
