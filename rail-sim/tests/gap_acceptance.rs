//! Gap acceptance at ring entries, MOBIL's check of the vehicle alongside and merging
//! from an acceleration lane, on hand-built situations.

use rail_sim::map::{BlockKind, LaneId, LaneKind, BLOCK_KINDS};
use rail_sim::math::Pose;
use rail_sim::traffic::{critical_gap, entry_stop, TrafficVehicle, CRITICAL_GAP, CRITICAL_GAP_MIN, MERGE_GAP};
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

const HALF: f64 = 0.5 * TrafficVehicle::SIZE.0;

fn only(kind: BlockKind, lanes: u8) -> SimConfig {
    let mut w = [0.0; 8];
    w[BLOCK_KINDS.iter().position(|k| *k == kind).unwrap()] = 1.0;
    SimConfig {
        map_blocks: 1,
        lanes,
        block_weights: w,
        traffic_density: 0.0,
        accident_prob: 0.0,
        ..SimConfig::default()
    }
}

fn vehicle(env: &DrivingEnv, lane: LaneId, s: f64, speed: f64) -> TrafficVehicle {
    let map = env.map();
    TrafficVehicle::new(map, lane, s, speed, speed.max(8.0), map.lane(lane).successors.first().copied())
}

/// A one-lane roundabout scene whose ring lane before the entry has room for a vehicle
/// 30 m ahead of its conflict zone: (env, entry lane, ring lane, zone start).
fn roundabout() -> (DrivingEnv, LaneId, LaneId, f64) {
    let mut env = DrivingEnv::new(only(BlockKind::Roundabout, 1)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    for seed in 0..100 {
        env.reset(seed, &mut obs);
        let map = env.map();
        let entry = map.lanes.iter().find(|l| !l.yields.is_empty()).expect("a roundabout has an entry");
        let (c, z0, _) = entry.yields[0];
        if z0 > 35.0 {
            return (env.clone(), entry.id, c, z0);
        }
    }
    panic!("no roundabout with a long enough ring lane in 100 seeds");
}

#[test]
fn the_critical_gap_shrinks_with_waiting_down_to_its_floor() {
    assert_eq!(critical_gap(0.0), CRITICAL_GAP);
    assert!((critical_gap(5.0) - (CRITICAL_GAP - 1.0)).abs() < 1e-12);
    assert_eq!(critical_gap(1e3), CRITICAL_GAP_MIN);
}

#[test]
fn a_ring_entry_waits_for_a_gap_longer_than_the_critical_gap() {
    let (mut env, entry, ring, z0) = roundabout();
    let stop_line = env.map().lane(entry).stop_line;
    assert!(stop_line > 0.0 && stop_line < env.map().lane(entry).length(), "stop line {stop_line}");
    let u = 6.0;
    // The entering vehicle stands with its front at the stop line; a ring vehicle at u m/s
    // reaches the conflict zone in `t` seconds.
    let at = |env: &DrivingEnv, t: f64| vehicle(env, ring, z0 - u * t - HALF, u);
    let waiting = vehicle(&env, entry, stop_line - HALF - 0.1, 0.0);

    let t = 0.75 * CRITICAL_GAP;
    let ring_car = at(&env, t);
    env.set_traffic(vec![waiting, ring_car]);
    let stop = entry_stop(env.map(), env.traffic(), env.lane_index(), 0, 0.0);
    assert!(stop.is_some_and(|d| d.abs() < 0.2), "a {t} s gap is refused at the line: {stop:?}");
    // After waiting long enough that the critical gap is below t, it goes.
    let waited = (CRITICAL_GAP - 0.5 * t) / 0.2;
    assert!(critical_gap(waited) < t);
    assert_eq!(entry_stop(env.map(), env.traffic(), env.lane_index(), 0, waited), None);

    let t = 1.25 * CRITICAL_GAP;
    let ring_car = at(&env, t);
    env.set_traffic(vec![waiting, ring_car]);
    assert_eq!(entry_stop(env.map(), env.traffic(), env.lane_index(), 0, 0.0), None, "a {t} s gap is taken");

    // A ring vehicle that has left the zone before the entering one could get there does
    // not hold it: the entering vehicle is 20 m before its line at 8 m/s (2.5 s), the
    // ring vehicle's rear leaves the zone now.
    let (_, _, z1) = env.map().lane(entry).yields[0];
    let gone = vehicle(&env, ring, z1 + HALF - 0.5, u);
    let coming = vehicle(&env, entry, stop_line - HALF - 20.0, 8.0);
    if coming.s > 0.0 {
        env.set_traffic(vec![coming, gone]);
        assert_eq!(entry_stop(env.map(), env.traffic(), env.lane_index(), 0, 0.0), None);
    }

    // Past the line it never stops.
    let past = vehicle(&env, entry, stop_line - HALF + 1.0, 1.0);
    env.set_traffic(vec![past, at(&env, 0.5)]);
    assert_eq!(entry_stop(env.map(), env.traffic(), env.lane_index(), 0, 0.0), None);
}

#[test]
fn traffic_never_shortens_its_gap_in_front_of_the_ego() {
    let (mut env, entry, ring, z0) = roundabout();
    let stop_line = env.map().lane(entry).stop_line;
    let u = 6.0;
    let t = 0.75 * CRITICAL_GAP;
    let s = z0 - u * t - HALF;
    let rl = env.map().lane(ring);
    let pose = Pose { pos: rl.geom.point(s, 0.0), heading: rl.geom.heading(s) };
    env.set_ego(pose, u);
    assert_eq!(env.ego_location().lane, ring);
    env.set_traffic(vec![vehicle(&env, entry, stop_line - HALF - 0.1, 0.0)]);
    // However long it waited, a gap shorter than the full critical gap to the ego is refused.
    assert!(entry_stop(env.map(), env.traffic(), env.lane_index(), 0, 1e3).is_some());
}

#[test]
fn mobil_never_changes_into_a_vehicle_alongside() {
    let mut env = DrivingEnv::new(only(BlockKind::Straight, 2)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(3, &mut obs);
    let map = env.map();
    let road = &map.roads[map.route.roads[1] as usize];
    let (left, right) = (road.lanes[0], road.lanes[1]);
    assert!(map.lane(left).length() > 60.0);
    // A fast car behind a crawling one on the left lane: the free right lane pays.
    let me = vehicle(&env, left, 20.0, 10.0);
    let slow = vehicle(&env, left, 35.0, 1.0);
    let mut me_fast = me;
    me_fast.v0 = 15.0;
    env.set_traffic(vec![me_fast, slow]);
    let model = *env.traffic_model();
    let go = model.mobil(env.map(), env.traffic(), env.lane_index(), 0, right, 15.0);
    assert!(go.is_some(), "the free lane is taken");
    // The same with a car right alongside (a little ahead, a little behind).
    for ds in [-1.0, 0.0, 1.0] {
        env.set_traffic(vec![me_fast, slow, vehicle(&env, right, 20.0 + ds, 10.0)]);
        let go = model.mobil(env.map(), env.traffic(), env.lane_index(), 0, right, 15.0);
        assert_eq!(go, None, "a car alongside at {ds:+} m blocks the change");
    }
}

#[test]
fn nobody_changes_onto_an_acceleration_lane() {
    let mut env = DrivingEnv::new(only(BlockKind::InRamp, 2)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(5, &mut obs);
    let map = env.map();
    let merge = map.lanes.iter().find(|l| l.kind == LaneKind::Merge).expect("an in-ramp has an acceleration lane");
    let main = merge.left.expect("it lies right of the main road");
    let left = map.lane(main).left.expect("two main lanes");
    // A car on the main lane beside the acceleration lane, stuck behind a crawling one
    // with the lane to its left taken by crawlers: the ending lane is the only way round.
    let mut traffic = vec![vehicle(&env, main, 5.0, 8.0)];
    for (lane, s) in [(main, 16.0), (left, 3.0), (left, 11.0), (left, 19.0)] {
        let mut c = vehicle(&env, lane, s, 0.5);
        c.v0 = 0.5;
        traffic.push(c);
    }
    env.set_traffic(traffic);
    for k in 0..150 {
        // The ego stays parked at its spawn point.
        env.step(&[0.0, -1.0], &mut obs);
        let t = &env.traffic()[0];
        assert_ne!(env.map().lane(t.lane).kind, LaneKind::Merge, "step {k}: a main-lane car changed onto it");
    }
}

#[test]
fn a_car_stopped_at_the_end_of_an_acceleration_lane_merges_into_a_free_gap() {
    let mut env = DrivingEnv::new(only(BlockKind::InRamp, 2)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(5, &mut obs);
    let map = env.map();
    let merge = map.lanes.iter().find(|l| l.kind == LaneKind::Merge).expect("an in-ramp has an acceleration lane");
    let (merge, len, main_road) = (merge.id, merge.length(), map.lane(merge.left.unwrap()).road);
    env.set_traffic(vec![vehicle(&env, merge, len - HALF - 0.5, 0.0)]);
    for _ in 0..200 {
        env.step(&[0.0, -1.0], &mut obs);
        let t = &env.traffic()[0];
        if t.lane != merge {
            assert_eq!(env.map().lane(t.lane).road, main_road, "it merged onto the main road");
            return;
        }
    }
    panic!("the stopped car never merged in 20 s");
}

/// A car on an in-ramp's acceleration lane 25 m before its end at `speed`, and a
/// main-lane car `lag` seconds (at its own speed) behind it at `follower`: does MOBIL let
/// the first one merge?
fn merge_with_lag(lag: f64, speed: f64, follower: f64) -> bool {
    let mut env = DrivingEnv::new(only(BlockKind::InRamp, 2)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(5, &mut obs);
    let map = env.map();
    let merge = map.lanes.iter().find(|l| l.kind == LaneKind::Merge).expect("an in-ramp has an acceleration lane");
    let (id, main) = (merge.id, merge.left.expect("it lies right of the main road"));
    let mut me = vehicle(&env, id, merge.length() - 25.0, speed);
    me.v0 = speed.max(me.v0);
    // The main lane runs beside the acceleration lane: the same arc length is alongside.
    let (s_main, _) = env.map().lane(main).geom.frenet(me.pose.pos);
    let behind = vehicle(&env, main, s_main - 2.0 * HALF - lag * follower, follower);
    env.set_traffic(vec![me, behind]);
    let model = *env.traffic_model();
    model.mobil(env.map(), env.traffic(), env.lane_index(), 0, main, 15.0).is_some()
}

#[test]
fn a_merge_needs_the_critical_lag_gap() {
    // Faster than the main lane (14 vs 8 m/s), the follower's IDM brakes at under 2 m/s^2
    // from a gap of 8 m, so MOBIL's bound alone would let the car cut in there; the lag
    // gap asks for 12 m.
    assert!(merge_with_lag(1.15 * MERGE_GAP, 14.0, 8.0), "a lag above the critical gap is taken");
    assert!(!merge_with_lag(0.85 * MERGE_GAP, 14.0, 8.0), "a lag below it is refused");
}
