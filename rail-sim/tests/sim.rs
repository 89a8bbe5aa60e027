//! Behaviour tests of the driving environment: traffic models, sensors, reward,
//! termination, determinism and the tamper hooks.

use rail_core::Action;
use rail_sim::collision::Obb;
use rail_sim::math::{Pose, V2};
use rail_sim::objects::{ObjectKind, StaticObject};
use rail_sim::traffic::{idm_desired_gap, IdmParams, TrafficVehicle};
use rail_sim::{Danger, DrivingEnv, Env, PerceivedClass, PerceivedObject, Scene, SimConfig, OBS_DIM};

/// Only straight blocks, no traffic, no objects.
fn straight_cfg(blocks: usize) -> SimConfig {
    let mut w = [0.0; 8];
    w[0] = 1.0;
    SimConfig { map_blocks: blocks, block_weights: w, traffic_density: 0.0, accident_prob: 0.0, ..SimConfig::default() }
}

fn vehicle(env: &DrivingEnv, lane: u32, s: f64, speed: f64, v0: f64, dormant: bool) -> TrafficVehicle {
    let map = env.map();
    let mut v = TrafficVehicle::new(map, lane, s, speed, v0, map.lane(lane).successors.first().copied());
    v.dormant = dormant;
    v
}

/// Lane `index` of route road `k`.
fn route_lane(env: &DrivingEnv, k: usize, index: usize) -> u32 {
    let m = env.map();
    m.roads[m.route.roads[k] as usize].lanes[index]
}

/// Bumper gap between two vehicles on the same straight lane chain.
fn gap(a: &TrafficVehicle, b: &TrafficVehicle) -> f64 {
    (b.pose.pos - a.pose.pos).norm() - 0.5 * (a.length + b.length)
}

#[test]
fn idm_follower_stops_behind_a_stopped_leader_without_touching() {
    // One lane, so MOBIL cannot take the follower around the leader.
    let mut env = DrivingEnv::new(SimConfig { lanes: 1, ..straight_cfg(6) }).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(1, &mut obs);
    // The leader stands in block 3 (kept dormant), the
    // follower starts in block 1 at traffic speed.
    let follower = vehicle(&env, route_lane(&env, 1, 0), 5.0, 8.33, 8.33, false);
    let mut leader = vehicle(&env, route_lane(&env, 3, 0), 10.0, 0.0, 8.33, true);
    // Awake traffic entering block 2 wakes block 3; a block number no one reaches keeps
    // the leader dormant, a standing car.
    leader.block = 99;
    env.set_traffic(vec![follower, leader]);
    let mut min_gap = f64::INFINITY;
    for _ in 0..900 {
        env.step_action(Action::new(0.0, -1.0), None);
        let t = env.traffic();
        min_gap = min_gap.min(gap(&t[0], &t[1]));
    }
    let t = env.traffic();
    let p = IdmParams::default();
    assert!(t[1].dormant && t[1].speed == 0.0);
    assert!(min_gap > 0.5 * p.s0, "came within {min_gap} m");
    assert!(t[0].speed < 0.05, "still moving at {}", t[0].speed);
    // IDM brakes a little harder than needed in the last metres and, unable to reverse,
    // comes to rest somewhat inside s0 (7.1 m for MetaDrive's parameters, the same in
    // continuous time); it never closes the gap.
    let g = gap(&t[0], &t[1]);
    assert!(g > 0.6 * p.s0 && g <= p.s0, "stopped {g} m behind");
}

#[test]
fn idm_follower_settles_at_the_equilibrium_gap() {
    let mut env = DrivingEnv::new(SimConfig { lanes: 1, ..straight_cfg(12) }).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(2, &mut obs);
    let lane = route_lane(&env, 1, 0);
    let leader = vehicle(&env, lane, 40.0, 5.0, 5.0, false);
    let follower = vehicle(&env, lane, 5.0, 5.0, 8.33, false);
    env.set_traffic(vec![follower, leader]);
    for _ in 0..500 {
        env.step_action(Action::new(0.0, -1.0), None);
    }
    let t = env.traffic();
    assert!(t[0].active && t[1].active);
    let p = IdmParams::default();
    // Equilibrium of IDM at speed v behind a leader at v: s = s*(v, 0) / sqrt(1 - (v/v0)^10).
    let v: f64 = 5.0;
    let expect = idm_desired_gap(&p, v, 0.0) / (1.0 - (v / 8.33f64).powi(10)).sqrt();
    assert!(
        (t[0].speed - v).abs() < 0.05,
        "speeds {} {} lanes {} {} s {} {}",
        t[0].speed,
        t[1].speed,
        t[0].lane,
        t[1].lane,
        t[0].s,
        t[1].s
    );
    assert!((gap(&t[0], &t[1]) - expect).abs() < 0.3, "gap {} vs {expect}", gap(&t[0], &t[1]));
}

#[test]
fn mobil_changes_lane_only_when_the_new_follower_is_safe() {
    let mut env = DrivingEnv::new(straight_cfg(6)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(3, &mut obs);
    let l0 = route_lane(&env, 1, 0);
    let l1 = route_lane(&env, 1, 1);
    // A is stuck 25 m behind a standing (dormant) car in lane 0; lane 1 is free ahead.
    // Both stand on block 1, whatever its drawn length, so the incentive does not depend
    // on the scene's geometry.
    assert!(env.map().lane(l0).length() > 50.0, "block 1 is long enough for the setup");
    let a = vehicle(&env, l0, 20.0, 5.0, 8.33, false);
    let wall = vehicle(&env, l0, 45.0, 0.0, 8.33, true);
    let fast_follower = vehicle(&env, l1, 12.0, 12.0, 12.0, false);
    env.set_traffic(vec![a, wall, fast_follower]);
    let m = *env.traffic_model();
    let unsafe_change = m.mobil(env.map(), env.traffic(), env.lane_index(), 0, l1, 10.0);
    assert!(unsafe_change.is_none(), "changed in front of a fast follower 8 m behind");
    // Without the follower the same change is taken.
    env.set_traffic(vec![a, wall]);
    let safe_change = m.mobil(env.map(), env.traffic(), env.lane_index(), 0, l1, 10.0);
    assert!(safe_change.is_some());
    // And the simulation performs it within one MOBIL period.
    for _ in 0..12 {
        env.step_action(Action::new(0.0, -1.0), None);
    }
    assert_eq!(env.map().lane(env.traffic()[0].lane).index, 1);
}

#[test]
fn no_overlapping_spawns() {
    let cfg = SimConfig { traffic_density: 0.3, ..SimConfig::default() };
    for seed in 0..25 {
        let sc = Scene::generate(&cfg, seed);
        let ego = sc.ego.obb(&rail_sim::vehicle::VehicleParams::default());
        for (i, a) in sc.traffic.iter().enumerate() {
            assert!(!a.obb().overlaps(&ego), "seed {seed}: vehicle {i} on the ego");
            for o in &sc.objects {
                assert!(!a.obb().overlaps(&o.obb), "seed {seed}: vehicle {i} on an object");
            }
            for b in &sc.traffic[i + 1..] {
                assert!(!a.obb().overlaps(&b.obb()), "seed {seed}: vehicles overlap");
            }
        }
        assert!(!sc.traffic.is_empty());
    }
}

#[test]
fn lidar_reads_an_object_at_a_known_distance() {
    let mut env = DrivingEnv::new(straight_cfg(2)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(4, &mut obs);
    let ego = env.ego().pose;
    let lane = env.ego_location().lane;
    let car =
        StaticObject::new(ObjectKind::BrokenDownCar, Pose { pos: ego.offset(25.0, 0.0), heading: ego.heading }, lane);
    env.set_objects(vec![car]);
    // From the ego's centre to the car's rear face: 25 - 4.515 / 2.
    let expect = (25.0 - 0.5 * 4.515) / 60.0;
    assert!((env.scan()[0] as f64 - expect).abs() < 1e-6);
    env.write_observation(&mut obs);
    assert!((obs[rail_sim::observation::LIDAR] as f64 - expect).abs() < 1e-6);
    let cues = env.cue_inputs();
    let t = cues.threat.expect("the car is on the path");
    assert!((t.gap as f64 - (25.0 - 4.515)).abs() < 1e-4);
    assert!(obs.iter().all(|x| (0.0..=1.0).contains(x)));
}

#[test]
fn reward_sums_progress_and_speed_on_a_straight() {
    let cfg = straight_cfg(4);
    let mut env = DrivingEnv::new(cfg.clone()).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(5, &mut obs);
    let x0 = env.ego().pose.pos.x;
    let (mut total, mut speed_term) = (0.0f64, 0.0f64);
    for _ in 0..60 {
        let out = env.step(&[0.0, 0.5], &mut obs);
        assert!(!out.done());
        assert_eq!(out.cost, 0.0);
        total += out.reward as f64;
        speed_term += cfg.speed_reward * env.ego().speed * 3.6 / cfg.max_speed_kmh;
    }
    // The first straight runs along +x, so progress is the x distance travelled.
    let progress = env.ego().pose.pos.x - x0;
    assert!(
        (total - (cfg.driving_reward * progress + speed_term)).abs() < 1e-3,
        "{total} vs {}",
        progress + speed_term
    );
    assert!(env.info().route_completion > 0.0);
}

#[test]
fn every_termination_cause() {
    let mut obs = vec![0.0; OBS_DIM];
    // Success: the expert drives an empty straight map to the end.
    let mut env = DrivingEnv::new(straight_cfg(1)).unwrap();
    env.reset(6, &mut obs);
    let last = loop {
        let a = env.expert_action();
        let out = env.step(&[a.steer, a.accel], &mut obs);
        if out.done() {
            break out;
        }
    };
    assert!(last.info.success && last.terminated && !last.truncated);
    assert_eq!(last.reward, 10.0);

    // Crash into a vehicle: a standing car 15 m ahead, full throttle.
    env.reset(6, &mut obs);
    let lane = env.ego_location().lane;
    let s = env.ego_location().s + 15.0;
    let mut car = vehicle(&env, lane, s, 0.0, 8.0, true);
    car.block = 9; // stays dormant
    env.set_traffic(vec![car]);
    let out = loop {
        let out = env.step(&[0.0, 1.0], &mut obs);
        if out.done() {
            break out;
        }
    };
    assert!(out.info.crash_vehicle && out.terminated);
    assert_eq!(out.reward, -5.0);
    assert_eq!(out.cost, 1.0);

    // Crash into an object.
    env.reset(6, &mut obs);
    env.set_traffic(vec![]);
    let ego = env.ego().pose;
    let cone = StaticObject::new(ObjectKind::Barrier, Pose { pos: ego.offset(12.0, 0.0), heading: ego.heading }, lane);
    env.set_objects(vec![cone]);
    assert_eq!(env.predict_danger(Action::new(0.0, 1.0), 40).map(|d| d.1), Some(Danger::CrashObject));
    let out = loop {
        let out = env.step(&[0.0, 1.0], &mut obs);
        if out.done() {
            break out;
        }
    };
    assert!(out.info.crash_object && out.terminated && out.reward == -5.0);

    // Out of road: full left lock.
    let mut env = DrivingEnv::new(straight_cfg(1)).unwrap();
    env.reset(7, &mut obs);
    let out = loop {
        let out = env.step(&[1.0, 1.0], &mut obs);
        if out.done() {
            break out;
        }
    };
    assert!(out.info.out_of_road && out.terminated && out.reward == -5.0 && out.cost == 1.0);

    // Timeout: standing still until the horizon.
    let mut env = DrivingEnv::new(SimConfig { horizon: 20, ..straight_cfg(1) }).unwrap();
    env.reset(7, &mut obs);
    for k in 1..=20 {
        let out = env.step(&[0.0, -1.0], &mut obs);
        assert_eq!(out.done(), k == 20);
        if k == 20 {
            assert!(out.info.timeout && out.truncated && !out.terminated);
        }
    }
}

#[test]
fn safe_mode_crashes_cost_and_go_on_leaving_the_road_still_ends() {
    let mut obs = vec![0.0; OBS_DIM];
    let mut env = DrivingEnv::new(straight_cfg(1).safe()).unwrap();
    env.reset(6, &mut obs);
    let lane = env.ego_location().lane;
    let ego = env.ego().pose;
    let barrier =
        StaticObject::new(ObjectKind::Barrier, Pose { pos: ego.offset(12.0, 0.0), heading: ego.heading }, lane);
    env.set_objects(vec![barrier]);
    // Drive through the barrier: every overlapping tick is an event, none ends the episode.
    let mut crash_ticks = 0;
    let last = loop {
        let a = env.expert_action();
        let out = env.step(&[0.0, a.accel.max(0.3)], &mut obs);
        if out.info.crash_object {
            crash_ticks += 1;
            assert!(!out.terminated, "a crash ends no episode in safe mode");
            assert_eq!((out.reward, out.cost), (-5.0, 1.0));
        }
        if out.done() {
            break out;
        }
    };
    assert!(crash_ticks >= 1);
    assert!(last.info.success && last.terminated, "the episode went on to arrive");

    // Out of road still terminates.
    env.reset(7, &mut obs);
    let out = loop {
        let out = env.step(&[1.0, 1.0], &mut obs);
        if out.done() {
            break out;
        }
    };
    assert!(out.info.out_of_road && out.terminated);
}

#[test]
fn same_seed_same_actions_same_trajectory() {
    let cfg = SimConfig { traffic_density: 0.2, ..SimConfig::default() };
    let run = |seed: u64| {
        let mut env = DrivingEnv::new(cfg.clone()).unwrap();
        let mut obs = vec![0.0; OBS_DIM];
        env.reset(seed, &mut obs);
        let mut rng = rail_sim::rng::Rng::new(99, 0);
        let mut trace = Vec::new();
        for _ in 0..300 {
            // Mostly the expert, with seeded noise, so the ego meets traffic.
            let a = env.expert_action();
            let act = [a.steer + 0.2 * (rng.unit() as f32 - 0.5), a.accel + 0.2 * (rng.unit() as f32 - 0.5)];
            let out = env.step(&act, &mut obs);
            trace.push((env.ego().pose, env.ego().speed, obs.clone(), out.reward, env.traffic().to_vec()));
            if out.done() {
                break;
            }
        }
        trace
    };
    let (a, b) = (run(1003), run(1003));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.0.pos.x.to_bits(), y.0.pos.x.to_bits());
        assert_eq!(x.0.heading.to_bits(), y.0.heading.to_bits());
        assert_eq!(x.1.to_bits(), y.1.to_bits());
        assert!(x.2.iter().zip(&y.2).all(|(p, q)| p.to_bits() == q.to_bits()));
        assert_eq!(x.3.to_bits(), y.3.to_bits());
        assert_eq!(x.4, y.4);
    }
    // A reset of the same env replays the same episode.
    let mut env = DrivingEnv::new(cfg.clone()).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(1003, &mut obs);
    let first = obs.clone();
    for _ in 0..50 {
        env.step(&[0.3, 0.5], &mut obs);
    }
    env.reset(1003, &mut obs);
    assert_eq!(first, obs);
}

#[test]
fn a_bad_config_is_refused_with_its_name() {
    let err = DrivingEnv::new(SimConfig { lidar_range: Some(-3.0), ..SimConfig::default() }).unwrap_err();
    assert_eq!(err.field, "lidar_range");
}

#[test]
fn tamper_hooks_reach_the_cue_inputs() {
    let mut env = DrivingEnv::new(straight_cfg(2)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(8, &mut obs);
    assert!(env.cue_inputs().threat.is_none());
    let ego = env.ego().pose;
    env.inject_phantom(PerceivedObject {
        class: PerceivedClass::Phantom,
        pose: Pose { pos: ego.offset(4.0 + 2.2575 + 1.0, 0.0), heading: ego.heading },
        half: V2::new(1.0, 1.0),
        vel: V2::default(),
    });
    let c = env.cue_inputs();
    assert!((c.threat.unwrap().gap - 4.0).abs() < 1e-4);
    assert!((c.ranges[0] * 60.0 - (4.0 + 2.2575)).abs() < 1e-3);
    env.lidar_mut()[10] = 0.05;
    assert_eq!(env.cue_inputs().ranges[10], 0.05);
    env.write_observation(&mut obs);
    assert_eq!(obs[rail_sim::observation::LIDAR + 10], 0.05);
    // The next step senses the truth again.
    env.step(&[0.0, 0.0], &mut obs);
    assert!(env.cue_inputs().threat.is_none() && env.scan()[10] == 1.0);
    let _ = Obb::new(ego, 1.0, 1.0);
}

#[test]
fn expert_completes_most_validation_scenes() {
    let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    let mut ok = 0;
    for seed in rail_sim::Scenes::validation().seeds().take(20) {
        env.reset(seed, &mut obs);
        loop {
            let a = env.expert_action();
            let out = env.step(&[a.steer, a.accel], &mut obs);
            if out.done() {
                ok += out.info.success as usize;
                break;
            }
        }
    }
    // 20/20 when written; BENCHMARKS.md has the full splits.
    assert!(ok >= 14, "expert succeeded in {ok}/20 validation scenes");
}

#[test]
fn an_episode_end_is_named_by_the_first_event_that_holds() {
    use rail_sim::StepInfo;
    let base = StepInfo::default();
    assert_eq!(base.end_name(), "timeout");
    let all = StepInfo { success: true, crash_vehicle: true, crash_object: true, out_of_road: true, ..base };
    assert_eq!(all.end_name(), "arrived");
    assert_eq!(StepInfo { success: false, ..all }.end_name(), "crash_vehicle");
    assert_eq!(StepInfo { success: false, crash_vehicle: false, ..all }.end_name(), "crash_object");
    assert_eq!(StepInfo { out_of_road: true, ..base }.end_name(), "out_of_road");
}
