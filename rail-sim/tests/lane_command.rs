//! The observation's lane command: three entries after either layout, a one-hot of the
//! expert's lane intent (the oracle) or of the same lane choice limited to the LiDAR's
//! range (the planner); the rest of the observation unchanged.

use rail_sim::observation::LANE_COMMAND_DIM;
use rail_sim::{DrivingEnv, Env, Expert, LaneCommand, LaneIntent, SimConfig};

fn one_hot(x: &[f32]) -> Option<usize> {
    let ones: Vec<usize> = (0..x.len()).filter(|&k| x[k] == 1.0).collect();
    let zeros = x.iter().filter(|&&v| v == 0.0).count();
    (ones.len() == 1 && zeros == x.len() - 1).then(|| ones[0])
}

#[test]
fn the_command_adds_three_entries_and_leaves_the_rest_alone() {
    for base in [SimConfig::haco(), SimConfig::haco().with_obs_v2()] {
        for command in [LaneCommand::Expert, LaneCommand::Planner] {
            let with = SimConfig { lane_command: command, ..base.clone() };
            assert_eq!(with.obs_dim(), base.obs_dim() + LANE_COMMAND_DIM);
            let (mut plain, mut cmd) = (DrivingEnv::new(base.clone()).unwrap(), DrivingEnv::new(with).unwrap());
            let (mut o, mut oc) = (vec![0.0f32; plain.obs_dim()], vec![0.0f32; cmd.obs_dim()]);
            plain.reset(1003, &mut o);
            cmd.reset(1003, &mut oc);
            let expert = Expert::default();
            let mut changes = 0;
            loop {
                assert_eq!(&oc[..o.len()], &o[..], "{command}: the layout before the command changed");
                let k = one_hot(&oc[o.len()..]).expect("a one-hot command");
                if command == LaneCommand::Expert {
                    assert_eq!(k, expert.intent(&cmd).index());
                }
                changes += usize::from(k != LaneIntent::Keep.index());
                // The same actions in both: the command is an observation, not a force.
                let a = plain.expert_action();
                let (d1, d2) = (plain.step_action(a, Some(&mut o)).done(), cmd.step_action(a, Some(&mut oc)).done());
                assert_eq!(d1, d2);
                if d1 {
                    break;
                }
            }
            assert!(changes > 0, "{command}: scene 1003 has lane changes");
        }
    }
}

#[test]
fn the_planner_is_the_experts_lane_choice_within_the_lidar_range() {
    // Over the HACO world's first test scenes, driven by the expert: the planner agrees
    // with the expert most of the time (they share the rules and the map) but not always
    // (it does not see what lies beyond 50 m), and with the sight of the expert's look-ups
    // it is the expert.
    let cfg = SimConfig { lane_command: LaneCommand::Planner, ..SimConfig::haco().with_obs_v2() };
    let mut env = DrivingEnv::new(cfg).unwrap();
    let mut obs = vec![0.0f32; env.obs_dim()];
    let expert = Expert::default();
    let far = Expert { sight: 1e6, ..Expert::default() };
    let (mut agree, mut ticks) = (0usize, 0usize);
    for seed in 1000..1006 {
        env.reset(seed, &mut obs);
        loop {
            let planner = one_hot(&obs[obs.len() - LANE_COMMAND_DIM..]).unwrap();
            agree += usize::from(planner == expert.intent(&env).index());
            assert_eq!(far.intent(&env), expert.intent(&env));
            ticks += 1;
            let a = env.expert_action();
            if env.step_action(a, Some(&mut obs)).done() {
                break;
            }
        }
    }
    let share = agree as f64 / ticks as f64;
    assert!(share > 0.9 && share < 1.0, "planner agrees with the expert on {share:.3} of {ticks} ticks");
}

#[test]
fn with_the_experts_sight_at_the_lidar_range_the_planner_is_the_humans_lane_choice() {
    let base = SimConfig::haco().with_obs_v2();
    let cfg = SimConfig { lane_command: LaneCommand::Planner, expert_sight: Some(base.lidar_range_m()), ..base };
    let mut env = DrivingEnv::new(cfg.clone()).unwrap();
    assert_eq!(env.expert().sight, 50.0);
    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut changes = 0;
    for seed in 1000..1004 {
        env.reset(seed, &mut obs);
        loop {
            let k = one_hot(&obs[obs.len() - LANE_COMMAND_DIM..]).unwrap();
            assert_eq!(k, env.expert().intent(&env).index(), "scene {seed}, tick {}", env.steps());
            changes += usize::from(k != LaneIntent::Keep.index());
            let a = env.expert_action();
            if env.step_action(a, Some(&mut obs)).done() {
                break;
            }
        }
    }
    assert!(changes > 0);
    let bad = SimConfig { expert_sight: Some(0.0), ..cfg };
    assert_eq!(bad.validate().unwrap_err().field, "expert_sight");
}
