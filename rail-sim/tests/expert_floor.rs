//! The privileged expert arrives without a crash on a fixed handful of test scenes, in the
//! default config and in the HACO preset (a floor; `expert_eval` measures whole splits).

use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

/// Scenes from the test split (one from validation), each one the expert failed on before the fix of one cause
/// (in both presets unless named), plus 1000:
/// * 1004, 1089: stood for good beside cones / a warning triangle on the next lane (the
///   static margin widened the rotated object's lateral extent into the ego's path);
/// * 1018 (HACO): nose-on to a cone row after a lane change, cured by the full-lock
///   escape at a crawl;
/// * 1014: drove onto an off-route junction branch mid change toward a lane that ends;
/// * 1020: crossed the outer ring lanes from an inner lane into a ring car beside it;
/// * 1036: ran off the end of an off-route junction stub;
/// * 1060: a traffic car that stopped mid lane change slid sideways into the ego;
/// * 1069 (HACO): a collision with ring traffic at the roundabout (gone with gap
///   acceptance at the entries);
/// * 1087: a slow ring entry;
/// * 534 (validation split, HACO): a car changing lanes on a ring's exit road into the
///   lane the ego turned into (gone with no discretionary lane change on the approach
///   to a merge and asymmetric gap acceptance at the entries).
const SEEDS: [u64; 11] = [534, 1000, 1004, 1014, 1018, 1020, 1036, 1060, 1069, 1087, 1089];

fn arrivals(cfg: SimConfig) -> (usize, Vec<u64>) {
    let mut env = DrivingEnv::new(cfg).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    let mut failed = Vec::new();
    for seed in SEEDS {
        env.reset(seed, &mut obs);
        loop {
            let a = env.expert_action();
            let out = env.step(&[a.steer, a.accel], &mut obs);
            if out.done() {
                if !out.info.success {
                    failed.push(seed);
                }
                break;
            }
        }
    }
    (SEEDS.len() - failed.len(), failed)
}

#[test]
fn expert_arrives_on_the_fixed_scenes_in_both_presets() {
    for (name, cfg) in [("default", SimConfig::default()), ("haco", SimConfig::haco())] {
        let (ok, failed) = arrivals(cfg);
        assert_eq!(ok, SEEDS.len(), "{name}: {ok}/{} arrivals, failed {failed:?}", SEEDS.len());
    }
}

#[test]
fn the_lane_intent_points_at_the_target_lane() {
    // Driving test scenes of the training world: the intent is Left exactly when the
    // target lane is the left neighbour, Right for the right one, Keep otherwise; both
    // changes happen, and a change ends with the ego on the lane it pointed at.
    use rail_sim::{Expert, LaneIntent};
    let expert = Expert::default();
    let mut env = DrivingEnv::new(SimConfig::haco()).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    let mut seen = [0usize; 3];
    for seed in 1000..1010 {
        env.reset(seed, &mut obs);
        let mut pending: Option<(u32, Option<u32>)> = None;
        loop {
            let loc = env.ego_location();
            let lane = env.map().lane(loc.lane).clone();
            let (target, _) = expert.target_lane(&env, expert.cruise_in(&env));
            let intent = expert.intent(&env);
            let want = if Some(target) == lane.left {
                LaneIntent::Left
            } else if Some(target) == lane.right {
                LaneIntent::Right
            } else {
                LaneIntent::Keep
            };
            assert_eq!(intent, want, "scene {seed}, tick {}", env.steps());
            seen[intent.index()] += 1;
            // The ego's lane changes while a change is intended: it lands on that neighbour.
            if let Some((from, to)) = pending {
                if loc.lane != from && env.map().lane(from).road == lane.road {
                    assert_eq!(Some(loc.lane), to, "scene {seed}, tick {}: landed elsewhere", env.steps());
                }
            }
            pending = match intent {
                LaneIntent::Keep => None,
                _ => Some((loc.lane, Some(target))),
            };
            let a = env.expert_action();
            if env.step(&[a.steer, a.accel], &mut obs).done() {
                break;
            }
        }
    }
    assert!(seen[0] > 0 && seen[2] > 0 && seen[1] > seen[0] + seen[2], "left / keep / right ticks {seen:?}");
}

#[test]
fn the_lane_intent_does_not_swing_from_side_to_side_while_waiting() {
    // At a crawl the expert starts no discretionary lane change, so while the ego waits
    // (at a ring entry's stop line, in a queue) its intent never points left and then
    // right, or right and then left, without driving off in between. Scene 1013's first
    // ring entry once swung between the entry's outer lanes for ten seconds, the target
    // following ring traffic across the lanes' successors.
    use rail_sim::{Expert, LaneIntent};
    let expert = Expert::default();
    let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    let mut waiting_ticks = 0usize;
    for seed in 1000..1020 {
        env.reset(seed, &mut obs);
        let mut side: Option<LaneIntent> = None;
        loop {
            if env.ego().speed < 0.5 {
                waiting_ticks += 1;
                let intent = expert.intent(&env);
                if intent != LaneIntent::Keep {
                    assert!(
                        side.is_none_or(|s| s == intent),
                        "scene {seed}, tick {}: intent {side:?} then {intent:?} while waiting",
                        env.steps()
                    );
                    side = Some(intent);
                }
            } else if env.ego().speed > 2.0 {
                side = None;
            }
            let a = env.expert_action();
            if env.step(&[a.steer, a.accel], &mut obs).done() {
                break;
            }
        }
    }
    assert!(waiting_ticks > 100, "the scenes must include waiting: {waiting_ticks} ticks");
}
