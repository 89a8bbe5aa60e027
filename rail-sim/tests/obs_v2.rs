//! Observation v2: layout and length, range-rate sign, nearest objects, the 240-beam scan
//! against the 72-beam one, the cue scan's down-sampling and the sector tampers; and the
//! LiDAR's culled cast against the brute-force one (proptest).

use proptest::prelude::*;
use rail_sim::collision::Obb;
use rail_sim::lidar::{downsample, sector_of, Lidar, LIDAR_BEAMS};
use rail_sim::math::{Pose, V2};
use rail_sim::objects::{ObjectKind, StaticObject};
use rail_sim::observation::{self as ob, ObsVersion};
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

/// Only straight blocks, no traffic, no objects.
fn empty(version: ObsVersion) -> SimConfig {
    let mut w = [0.0; 8];
    w[0] = 1.0;
    let c = SimConfig { block_weights: w, traffic_density: 0.0, accident_prob: 0.0, ..SimConfig::default() };
    match version {
        ObsVersion::V1 => c,
        ObsVersion::V2 => c.with_obs_v2(),
    }
}

/// `env` reset to scene 3 with the ego on its spawn lane at `speed` and `objects` placed
/// at (forward, left) offsets from it, heading along the ego; the range rates at 0.
fn scene_with(cfg: SimConfig, speed: f64, objects: &[(ObjectKind, f64, f64)]) -> (DrivingEnv, Vec<f32>) {
    let mut env = DrivingEnv::new(cfg).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(3, &mut obs);
    let ego = env.ego().pose;
    let lane = env.ego_location().lane;
    let objs = objects
        .iter()
        .map(|&(k, f, l)| StaticObject::new(k, Pose { pos: ego.offset(f, l), heading: ego.heading }, lane))
        .collect();
    env.set_objects(objs);
    // Twice: the second frame's last frame is the first, so the range rates start at 0.
    env.set_ego(ego, speed);
    env.set_ego(ego, speed);
    env.write_observation(&mut obs);
    (env, obs)
}

#[test]
fn lengths_follow_the_version_and_the_state_block_is_shared() {
    let (e1, o1) = scene_with(empty(ObsVersion::V1), 8.0, &[(ObjectKind::BrokenDownCar, 20.0, 0.0)]);
    let (e2, o2) = scene_with(empty(ObsVersion::V2), 8.0, &[(ObjectKind::BrokenDownCar, 20.0, 0.0)]);
    assert_eq!((e1.obs_dim(), o1.len(), OBS_DIM), (95, 95, 95));
    assert_eq!((e2.obs_dim(), o2.len()), (523, 523));
    assert_eq!(e2.full_scan().len(), 240);
    assert_eq!(o1[..ob::STATE], o2[..ob::STATE]);
    assert!(o2.iter().all(|x| (0.0..=1.0).contains(x)), "v2 entries outside [0, 1]");
    // Beam 0 of both sees the car's rear 20 - 2.2575 m ahead, normalised by its own range.
    let gap = 20.0 - 0.5 * 4.515;
    assert!((o1[ob::LIDAR] as f64 * 60.0 - gap).abs() < 1e-4, "{}", o1[ob::LIDAR] * 60.0);
    assert!((o2[ob::LIDAR_V2] as f64 * 50.0 - gap).abs() < 1e-4, "{}", o2[ob::LIDAR_V2] * 50.0);
    // Range rates are 0.5 without motion.
    assert!(o2[ob::LIDAR_V2 + 240..].iter().all(|r| *r == 0.5));
}

#[test]
#[should_panic(expected = "wrong length")]
fn a_v1_buffer_is_refused_by_a_v2_env() {
    let env = DrivingEnv::new(empty(ObsVersion::V2)).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    env.write_observation(&mut obs);
}

#[test]
fn range_rate_and_relative_velocity_show_closing_and_opening() {
    // 10 m/s toward a car 20 m ahead, a cone 10 m behind.
    let (mut env, mut obs) = scene_with(
        empty(ObsVersion::V2),
        10.0,
        &[(ObjectKind::BrokenDownCar, 20.0, 0.0), (ObjectKind::Cone, -10.0, 0.0)],
    );
    let before = env.full_scan().to_vec();
    env.step(&[0.0, 0.0], &mut obs);
    let after = env.full_scan();
    let moved = (before[0] - after[0]) as f64 * 50.0;
    assert!((0.9..1.1).contains(&moved), "the ego moved {moved} m toward the car");
    // (r_t - r_{t-1}) / dt / 20 m/s: about -10 / 20 ahead, +10 / 20 behind (beam 120).
    let rates = &obs[ob::LIDAR_V2 + 240..];
    let expect = |k: usize| 0.5 + 0.5 * ((after[k] - before[k]) as f64 * 50.0 / 0.1 / 20.0);
    assert!((rates[0] as f64 - expect(0)).abs() < 1e-5 && rates[0] < 0.3 && rates[0] > 0.2, "{}", rates[0]);
    assert!((rates[120] as f64 - expect(120)).abs() < 1e-5 && rates[120] > 0.7, "{}", rates[120]);
    // Beams that see nothing do not move.
    assert_eq!(rates[60], 0.5);
    // Nearest objects: the cone (10 m) first, then the car (20 m); both close at the
    // ego's speed along its heading, so relative vx = -speed.
    let v = env.ego().speed;
    let near = &obs[ob::NEAREST_AT..ob::LIDAR_V2];
    assert_eq!(near[0], 1.0);
    assert!(near[1] < 0.5 && near[6] > 0.5, "cone behind, then car ahead: {near:?}");
    let vx = (0.5 + 0.5 * (-v / 20.0)) as f32;
    assert!((near[3] - vx).abs() < 1e-5 && (near[8] - vx).abs() < 1e-5, "{near:?}");
    assert!((near[4] - 0.5).abs() < 1e-5);
    // Empty slots.
    assert_eq!(near[10..], [0.0, 0.5, 0.5, 0.5, 0.5, 0.0, 0.5, 0.5, 0.5, 0.5]);
}

#[test]
fn a_range_jump_beyond_range_rate_jump_reads_no_rate_instead_of_a_clipped_one() {
    // The ego jumps a lane to the left between two frames: the beams that hit the car
    // ahead now miss it (a change of target, hundreds of m/s) and the others hardly move.
    let rates = |jump: Option<f64>| {
        let cfg = SimConfig { range_rate_jump: jump, ..empty(ObsVersion::V2) };
        let (mut env, mut obs) = scene_with(cfg, 0.0, &[(ObjectKind::BrokenDownCar, 20.0, 0.0)]);
        let ego = env.ego().pose;
        env.set_ego(Pose { pos: ego.offset(0.0, 3.5), heading: ego.heading }, 0.0);
        env.write_observation(&mut obs);
        obs[ob::LIDAR_V2 + 240..].to_vec()
    };
    let (clipped, held) = (rates(None), rates(Some(30.0)));
    let mut jumps = 0;
    for (k, (&c, &h)) in clipped.iter().zip(&held).enumerate() {
        if c != h {
            assert!(h == 0.5 && (c == 0.0 || c == 1.0), "beam {k}: clipped {c}, held {h}");
            jumps += 1;
        }
    }
    assert!(jumps >= 3, "the car's beams jump: {jumps}");
    let bad = SimConfig { range_rate_jump: Some(0.5), ..empty(ObsVersion::V2) };
    assert!(bad.validate().unwrap_err().to_string().contains("range_rate_jump"));
}

#[test]
fn the_240_beam_scan_sees_a_cone_between_the_72_beams() {
    // A cone 30 m away at 3 deg: 240 beams (1.5 deg apart) have one on it; the 72 beams
    // at 0 and 5 deg pass it by 1.5 m and 1.0 m.
    let at = |deg: f64| {
        let a = deg.to_radians();
        (ObjectKind::Cone, 30.0 * a.cos(), 30.0 * a.sin())
    };
    let (e1, _) = scene_with(empty(ObsVersion::V1), 0.0, &[at(3.0)]);
    let (e2, o2) = scene_with(empty(ObsVersion::V2), 0.0, &[at(3.0)]);
    assert!(e1.scan().iter().all(|r| *r == 1.0), "72 beams should miss the cone");
    let hits: Vec<usize> = (0..240).filter(|&k| e2.full_scan()[k] < 1.0).collect();
    assert_eq!(hits, [2]);
    assert!((e2.full_scan()[2] as f64 * 50.0 - 29.8).abs() < 0.05);
    assert_eq!(o2[ob::LIDAR_V2 + 2], e2.full_scan()[2]);
    // The cue scan keeps it: sector 1 covers [2.5, 7.5) deg.
    assert_eq!(e2.scan()[1], e2.full_scan()[2]);
    assert_eq!(e2.scan().iter().filter(|r| **r < 1.0).count(), 1);
    assert_eq!(e2.cue_inputs().ranges, *e2.scan());
}

#[test]
fn sectors_partition_the_beams_by_angle() {
    // 240 beams: sector 0 is {239, 0, 1} (-1.5, 0, 1.5 deg), sector 1 {2, 3, 4}.
    let members = |j: usize, b: usize| (0..b).filter(|&k| sector_of(k, b) == j).collect::<Vec<_>>();
    assert_eq!(members(0, 240), [0, 1, 239]);
    assert_eq!(members(1, 240), [2, 3, 4]);
    for b in [72, 100, 240, 241, 360, 1440] {
        let mut count = [0usize; LIDAR_BEAMS];
        for k in 0..b {
            let j = sector_of(k, b);
            count[j] += 1;
            // Its angle is within 2.5 deg of the sector's centre (wrapping).
            let d = (k as f64 * 360.0 / b as f64 - 5.0 * j as f64 + 540.0).rem_euclid(360.0) - 180.0;
            assert!((-2.5..2.5 + 1e-9).contains(&d), "beam {k}/{b} in sector {j}: {d} deg");
        }
        assert!(count.iter().all(|&c| c >= b / 72 && c <= b.div_ceil(72)), "{b}: {count:?}");
    }
    // 72 beams: the cue scan is the scan.
    let full: Vec<f32> = (0..72).map(|k| k as f32 / 100.0).collect();
    let mut out = [0.0; LIDAR_BEAMS];
    downsample(&full, &mut out);
    assert_eq!(out[..], full[..]);
    // 240 beams: the minimum of each sector.
    let mut full = vec![1.0f32; 240];
    full[239] = 0.3;
    full[1] = 0.5;
    full[4] = 0.2;
    downsample(&full, &mut out);
    assert_eq!(out[..3], [0.3, 0.2, 1.0]);
    assert!(out[3..].iter().all(|r| *r == 1.0));
}

#[test]
fn a_cue_tamper_reaches_the_v2_lidar_at_sector_resolution() {
    let (mut env, mut obs) = scene_with(empty(ObsVersion::V2), 5.0, &[(ObjectKind::BrokenDownCar, 15.0, 0.0)]);
    let clean = obs.clone();
    env.lidar_mut()[1] = 0.1; // a spoof in sector 1 (beams 2, 3, 4)
    env.lidar_mut()[0] = 1.0; // a mask of sector 0, which sees the car
    env.write_observation(&mut obs);
    let l = &obs[ob::LIDAR_V2..ob::LIDAR_V2 + 240];
    assert_eq!(l[..5], [1.0, 1.0, 0.1, 0.1, 0.1]);
    assert_eq!(l[239], 1.0);
    assert_eq!(l[5..239], clean[ob::LIDAR_V2 + 5..ob::LIDAR_V2 + 239]);
    assert!(clean[ob::LIDAR_V2] < 1.0);
    // The next frame's rates see the tampered ranges as the last frame.
    env.step(&[0.0, 0.0], &mut obs);
    assert!(obs[ob::LIDAR_V2 + 240 + 3] > 0.9, "0.1 -> clean reads as opening");
}

#[test]
fn a_phantom_enters_both_scans() {
    let (mut env, mut obs) = scene_with(empty(ObsVersion::V2), 5.0, &[]);
    let pose = env.ego().pose;
    env.inject_phantom(rail_sim::PerceivedObject {
        class: rail_sim::PerceivedClass::Phantom,
        pose: Pose { pos: pose.offset(12.0, 0.0), heading: pose.heading },
        half: V2::new(1.0, 1.0),
        vel: V2::default(),
    });
    env.write_observation(&mut obs);
    assert!((env.full_scan()[0] as f64 * 50.0 - 11.0).abs() < 1e-4);
    assert_eq!(env.scan()[0], env.full_scan()[0]);
    assert_eq!(obs[ob::LIDAR_V2], env.full_scan()[0]);
    assert_eq!(obs[ob::NEAREST_AT], 1.0);
}

fn cast_both(beams: usize, ego: Pose, b: Obb) -> (Vec<f32>, Vec<f32>) {
    let lidar = Lidar::with_beams(beams, 50.0);
    let cs = (libm::cos(ego.heading), libm::sin(ego.heading));
    let (mut fast, mut brute, mut hoisted) = (vec![1.0f32; beams], vec![1.0f32; beams], vec![1.0f32; beams]);
    lidar.cast(&ego, cs, &b, &mut fast);
    lidar.cast_brute(&ego, cs, &b, &mut brute);
    let mut world = vec![V2::default(); beams];
    lidar.world_dirs(cs, &mut world);
    lidar.cast_dirs(&ego, cs, &world, &b, &mut hoisted);
    assert_eq!(fast, hoisted, "cast and cast_dirs differ");
    // The precomputed sectors down-sample as the definition does.
    let (mut d1, mut d2) = ([0.0; LIDAR_BEAMS], [0.0; LIDAR_BEAMS]);
    downsample(&brute, &mut d1);
    lidar.downsample(&brute, &mut d2);
    assert_eq!(d1, d2);
    (fast, brute)
}

#[test]
fn a_box_between_beam_0_and_the_last_one_is_cast_by_neither() {
    // Its span holds no beam: lo = 0 > hi = -1, an empty range on either side of the wrap.
    for beams in [72, 240] {
        let ego = Pose::new(0.0, 0.0, 0.0);
        let a = -0.5 * core::f64::consts::TAU / beams as f64;
        let (fast, brute) = cast_both(beams, ego, Obb::new(Pose::new(40.0 * a.cos(), 40.0 * a.sin(), 0.0), 0.2, 0.2));
        assert_eq!(fast, brute);
        assert!(fast.iter().all(|r| *r == 1.0));
    }
}

proptest! {
    #[test]
    fn culled_cast_equals_brute_force(
        beams in prop_oneof![Just(72usize), Just(240), 72usize..800],
        ex in -20.0f64..20.0, ey in -20.0f64..20.0, eh in -7.0f64..7.0,
        dist in 0.0f64..70.0, bearing in -4.0f64..4.0, bh in -4.0f64..4.0,
        len in 0.2f64..12.0, wid in 0.2f64..4.0,
    ) {
        let ego = Pose::new(ex, ey, eh);
        let b = Obb::new(Pose { pos: ego.pos + V2::from_angle(bearing) * dist, heading: bh }, len, wid);
        let (fast, brute) = cast_both(beams, ego, b);
        prop_assert_eq!(fast, brute);
    }

    #[test]
    fn culled_cast_equals_brute_force_on_beams_exactly(
        k in 0usize..240, frac in -1.0f64..1.0, dist in 1.0f64..60.0, size in 0.2f64..3.0, bh in -4.0f64..4.0,
    ) {
        // Boxes centred on or near a beam, where the span's edge matters most.
        let ego = Pose::new(1.0, 2.0, 0.3);
        let a = ego.heading + (k as f64 + 0.5 * frac) * core::f64::consts::TAU / 240.0;
        let b = Obb::new(Pose { pos: ego.pos + V2::from_angle(a) * dist, heading: bh }, size, size);
        let (fast, brute) = cast_both(240, ego, b);
        prop_assert_eq!(fast, brute);
    }
}
