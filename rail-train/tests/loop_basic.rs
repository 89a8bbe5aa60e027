//! The RAIL loop end to end on tiny networks: annotations, counters, determinism and
//! resume from a checkpoint.

use rail_sim::SimConfig;
use rail_train::algo::Sac;
use rail_train::rail_loop::{LoopConfig, RailTrainer};
use rail_train::run_dir::RunDir;

fn tiny(steps: u64) -> LoopConfig {
    LoopConfig {
        seed: 3,
        steps,
        learning_starts: 50,
        batch: 16,
        hidden: vec![16, 16],
        lr: 1e-3,
        replay_capacity: 1_000,
        checkpoint_every: 0,
        ood_calibration_scenes: 2,
        // Short episodes, so a few hundred steps cross several episode boundaries.
        sim: SimConfig { horizon: 60, ..SimConfig::haco() },
        ..LoopConfig::default()
    }
}

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rail-loop-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn loop_runs_and_counts_what_it_stores() {
    let mut t = RailTrainer::new(tiny(300)).unwrap();
    let mut episodes = 0;
    t.run_until(300, |_| true, |_, _| episodes += 1).unwrap();
    let c = t.counters();
    assert_eq!(c.env_steps, 300);
    assert_eq!(c.episodes, episodes);
    assert_eq!(t.replay.pushed(), 300, "every step is stored");
    assert_eq!(c.updates, 300 - 50, "one update per step after learning_starts");
    assert_eq!(t.agent.updates(), c.updates);
    assert_eq!(t.world.rail().state().tick(), 300, "the controller stepped once per tick");
    // Annotations agree with the counters.
    let (mut takeover, mut starts, mut shield, mut events) = (0, 0, 0, 0);
    for i in 0..t.replay.len() {
        let a = t.replay.annotation(i);
        takeover += u64::from(a.flags.takeover);
        starts += u64::from(a.flags.takeover_start);
        shield += u64::from(a.flags.shield_active);
        events += u64::from(a.flags.safety_event);
        assert!((0.0..=1.0).contains(&a.irs));
        assert_eq!(a.flags.shield_active, a.alpha > 0.0);
        assert_eq!(a.arm.is_some(), a.alpha > 0.0 || a.flags.input_flagged, "an arm exactly when the shield acts");
    }
    assert_eq!(takeover, c.takeover_ticks);
    assert_eq!(starts, c.takeovers);
    assert_eq!(shield, c.shield_ticks);
    assert_eq!(events, c.safety_violations);
    // An untrained policy deviates from the expert: the simulated human must step in.
    assert!(c.takeovers > 0, "no takeover in 300 random/untrained steps");
}

#[test]
fn same_seed_same_run() {
    let mut a = RailTrainer::new(tiny(120)).unwrap();
    let mut b = RailTrainer::new(tiny(120)).unwrap();
    a.run_until(120, |_| true, |_, _| {}).unwrap();
    b.run_until(120, |_| true, |_, _| {}).unwrap();
    assert_eq!(a.counters(), b.counters());
    assert_eq!(a.agent.actor(), b.agent.actor());
    assert_eq!(format!("{:?}", a.world.rail().state()), format!("{:?}", b.world.rail().state()));
}

#[test]
fn resume_from_a_checkpoint_continues_the_uninterrupted_run_exactly() {
    resume_case("resume", tiny(260));
}

/// The same with behaviour cloning on takeovers and standardised observations: the
/// statistics travel in the agent's checkpoint.
#[test]
fn resume_with_bc_and_obs_norm_continues_exactly() {
    let cfg = LoopConfig { bc_weight: 10.0, obs_norm: true, ..tiny(260) };
    let t = RailTrainer::new(cfg.clone()).unwrap();
    let n = t.agent.config().obs_norm.as_ref().expect("obs_norm on: the agent standardises");
    assert!(n.scale.iter().all(|&s| s >= rail_train::rail_loop::OBS_NORM_MIN_SCALE));
    assert!(n.shift.iter().all(|&m| (0.0..=1.0).contains(&m)), "rail-sim's observations lie in [0, 1]");
    // Behaviour cloning is the run's auxiliary actor loss, not a SAC setting.
    let losses = t.agent.actor_losses();
    assert_eq!(losses.len(), 1);
    assert_eq!(losses[0].name(), "bc_loss");
    drop(t);
    resume_case("resume-bc", cfg);
}

fn resume_case(name: &str, cfg: LoopConfig) {
    let total = cfg.steps;
    // Uninterrupted reference.
    let mut full = RailTrainer::new(cfg.clone()).unwrap();
    let mut boundary = None;
    full.run_until(
        total,
        |_| true,
        |t, _| {
            if boundary.is_none() && t.counters().env_steps >= 100 {
                boundary = Some(t.counters().env_steps);
            }
        },
    )
    .unwrap();
    let boundary = boundary.expect("an episode ends between 100 and 260 steps");

    // Interrupted run: stop at the same episode boundary, checkpoint, drop everything.
    let dir = RunDir::create(tmpdir(name)).unwrap();
    dir.write_config(&cfg).unwrap();
    let mut first = RailTrainer::new(cfg.clone()).unwrap();
    first.run_until(total, |t| t.counters().env_steps < boundary, |_, _| {}).unwrap();
    assert!(first.at_episode_boundary());
    assert_eq!(first.counters().env_steps, boundary);
    let ck = dir.save_checkpoint(&first).unwrap();
    assert_eq!(dir.latest_checkpoint().unwrap(), Some(ck.clone()));
    let saved_actor = first.agent.actor().clone();
    let saved_theta = first.world.rail().state().bandit().theta();
    let saved_rail = format!("{:?}", first.world.rail().state());
    drop(first);

    let mut resumed = dir.resume::<Sac>(dir.read_config().unwrap(), &ck).unwrap();
    assert_eq!(resumed.counters().env_steps, boundary);
    assert_eq!(resumed.agent.actor(), &saved_actor, "weights come back");
    assert_eq!(resumed.world.rail().state().bandit().theta(), saved_theta, "bandit comes back");
    assert_eq!(resumed.world.rail().state().tick() as u64, boundary);
    assert_eq!(format!("{:?}", resumed.world.rail().state()), saved_rail, "the whole controller state comes back");
    resumed.run_until(total, |_| true, |_, _| {}).unwrap();

    assert_eq!(resumed.counters(), full.counters());
    assert_eq!(resumed.agent.actor(), full.agent.actor(), "resumed learning equals uninterrupted learning");
    assert_eq!(resumed.agent.config(), full.agent.config());
    assert_eq!(resumed.world.rail().state().bandit().theta(), full.world.rail().state().bandit().theta());
    assert_eq!(format!("{:?}", resumed.world.rail().state()), format!("{:?}", full.world.rail().state()));
    let _ = std::fs::remove_dir_all(dir.path());
}

/// A checkpoint without the controller's state (as written before it was saved) is
/// refused by resume and by evaluation, naming the missing file, rather than going on
/// with a fresh controller; a state that does not fit the run's controller is refused
/// with the field at fault.
#[test]
fn a_checkpoint_without_a_valid_controller_state_is_refused() {
    let cfg = tiny(80);
    let dir = RunDir::create(tmpdir("no-rail-state")).unwrap();
    dir.write_config(&cfg).unwrap();
    let mut t = RailTrainer::new(cfg.clone()).unwrap();
    t.run_until(80, |t| !t.at_episode_boundary() || t.counters().episodes == 0, |_, _| {}).unwrap();
    assert!(t.at_episode_boundary());
    let ck = dir.save_checkpoint(&t).unwrap();
    let file = ck.join(rail_train::run_dir::RAIL_STATE_FILE);
    let saved = std::fs::read_to_string(&file).unwrap();
    assert!(dir.resume::<Sac>(cfg.clone(), &ck).is_ok(), "the complete checkpoint resumes");

    // The trainer's Debug is huge: take the error alone.
    let resume_err = |cfg: LoopConfig| match dir.resume::<Sac>(cfg, &ck) {
        Ok(_) => panic!("resumed a checkpoint that should be refused"),
        Err(e) => e.to_string(),
    };
    std::fs::remove_file(&file).unwrap();
    let e = resume_err(cfg.clone());
    assert!(e.contains("rail_state.json") && e.contains("missing"), "{e}");
    let ecfg = rail_train::eval::EvalConfig { scenes: 1, attacks: vec!["none".into()], ..Default::default() };
    let e = rail_train::cli::eval::eval_in(&dir, &ecfg, true).unwrap_err().to_string();
    assert!(e.contains("rail_state.json") && e.contains("missing"), "{e}");

    // Authority above 1: no controller is ever in that state.
    let mut v: serde_json::Value = serde_json::from_str(&saved).unwrap();
    v["alpha"] = serde_json::json!(1.5);
    std::fs::write(&file, v.to_string()).unwrap();
    let e = resume_err(cfg);
    assert!(e.contains("saved controller state") && e.contains("alpha"), "{e}");
    let _ = std::fs::remove_dir_all(dir.path());
}

/// The learner's settings from `algo_settings` reach the agent (laid over the shared
/// ones), and an unknown learner or setting is refused with its name.
#[test]
fn learner_settings_reach_the_agent_and_bad_ones_are_named() {
    let mut cfg = tiny(0);
    cfg.algo_settings.insert("actor_lr".into(), serde_json::json!(0.25));
    cfg.algo_settings.insert("target_entropy".into(), serde_json::json!(-1.5));
    let t = RailTrainer::new(cfg.clone()).unwrap();
    let c = t.agent.config();
    assert_eq!((c.actor_lr, c.critic_lr, c.target_entropy), (0.25, 1e-3, Some(-1.5)));
    cfg.algo_settings.insert("actor_lrr".into(), serde_json::json!(1));
    let e = RailTrainer::new(cfg).unwrap_err().to_string();
    assert!(e.contains("unknown sac setting `actor_lrr`") && e.contains("actor_lr, alpha_lr"), "{e}");
    let e = RailTrainer::new(LoopConfig { algo: "trpo".into(), ..tiny(0) }).unwrap_err().to_string();
    assert!(e.contains("unknown algorithm `trpo`") && e.contains("known: sac"), "{e}");
    let e = RailTrainer::new(LoopConfig { algo: "ppo".into(), ..tiny(0) }).unwrap_err().to_string();
    assert!(e.contains("learner `ppo`") && e.contains("this trainer is `sac`"), "{e}");
}

/// Replay rows of the human-in-the-loop run keep the agent's proposal beside the
/// executed action, and the takeover cost on (only) the first step of each takeover.
#[test]
fn replay_rows_keep_both_actions_and_the_takeover_cost() {
    let mut t = RailTrainer::new(tiny(300)).unwrap();
    t.run_until(300, |_| true, |_, _| {}).unwrap();
    let (mut starts, mut charged) = (0, 0);
    for i in 0..t.replay.len() {
        let a = t.replay.annotation(i);
        if a.takeover_cost > 0.0 {
            assert!(a.flags.takeover_start, "slot {i}: a cost off a takeover start");
            charged += 1;
        }
        starts += usize::from(a.flags.takeover_start);
    }
    assert_eq!(starts as u64, t.counters().takeovers, "every takeover start is stored");
    assert!(starts > 0 && charged > 0, "the simulated human took over ({starts}) and was charged ({charged})");
    // In a batch, the human's rows carry the human's action as executed and the agent's
    // own proposal beside it.
    let (mut b, mut rng) = (rail_train::Batch::default(), rail_train::rng::rng_for(0, 0));
    t.replay.sample(256, &mut b, &mut rng).unwrap();
    let ad = 2;
    let human_differs = (0..b.size)
        .filter(|&k| b.takeover[k] > 0.0 && b.actions[k * ad..(k + 1) * ad] != b.agent_actions[k * ad..(k + 1) * ad])
        .count();
    assert!(human_differs > 0, "{} human rows", b.human_rows());
}

/// Evaluation puts back the controller the checkpoint saved: its report equals one with
/// the trained controller itself, and differs from one with a fresh controller (whose
/// bandit has learnt nothing), so a missed restore shows.
#[test]
fn evaluation_uses_the_checkpointed_controller() {
    let cfg = LoopConfig { attack: "spoof".into(), ..tiny(260) };
    let dir = RunDir::create(tmpdir("eval-controller")).unwrap();
    dir.write_config(&cfg).unwrap();
    let mut t = RailTrainer::new(cfg.clone()).unwrap();
    t.run_until(260, |t| t.counters().env_steps < 200 || !t.at_episode_boundary(), |_, _| {}).unwrap();
    assert!(t.at_episode_boundary());
    dir.save_checkpoint(&t).unwrap();
    let ecfg = rail_train::eval::EvalConfig {
        scenes: 3,
        attacks: vec!["none".into(), "spoof".into(), "can".into()],
        ..Default::default()
    };
    let from_disk = rail_train::cli::eval::eval_in(&dir, &ecfg, true).unwrap();
    let net = t.agent.policy_net();
    let live = rail_train::eval::evaluate(
        &cfg,
        &rail_train::eval::GreedyActor::new(net.clone()),
        t.world.rail(),
        &ecfg,
        t.counters(),
        &|| {},
    )
    .unwrap();
    assert_eq!(from_disk, live);
    let rail_cfg =
        rail_train::rail_loop::calibrated_rail_config(&cfg.sim, cfg.ood_calibration_scenes, cfg.seed).unwrap();
    let fresh = rail_core::Rail::new(rail_cfg).unwrap();
    let untrained = rail_train::eval::evaluate(
        &cfg,
        &rail_train::eval::GreedyActor::new(net.clone()),
        &fresh,
        &ecfg,
        t.counters(),
        &|| {},
    )
    .unwrap();
    assert_ne!(from_disk, untrained, "the learnt controller changes the evaluation");
    let _ = std::fs::remove_dir_all(dir.path());
}

#[test]
fn an_observing_layer_computes_the_same_risk_and_never_touches_the_action() {
    use rail_core::{Action, Rail};
    use rail_train::rail_loop::{build_world, AttackKind};
    let cfg = tiny(100);
    let rail = Rail::new(cfg.rail_config().unwrap()).unwrap();
    let observing = LoopConfig { layer_acts: false, ..cfg.clone() };
    let mut acting = build_world(&cfg, rail.clone(), false, AttackKind::LidarSpoof, 7).unwrap();
    let mut watching = build_world(&observing, rail, false, AttackKind::LidarSpoof, 7).unwrap();
    let n = cfg.sim.obs_dim();
    let (mut o1, mut o2) = (vec![0.0; n], vec![0.0; n]);
    acting.reset(1000, &mut o1);
    watching.reset(1000, &mut o2);
    // Full throttle into whatever is ahead, under spoofing: the acting layer steps in.
    let a = Action::new(0.0, 1.0);
    let (mut shielded, mut compared) = (0, 0);
    for _ in 0..60 {
        let (t1, t2) = (acting.tick(a, &mut o1), watching.tick(a, &mut o2));
        assert_eq!(t2.executed, a, "the observing layer executes the policy's action");
        assert_eq!((t2.audit.alpha, t2.audit.arm, t2.audit.executed), (0.0, None, a));
        shielded += usize::from(t1.audit.alpha > 0.0);
        if t1.executed == t2.executed && o1 == o2 {
            // Same state so far: the controller saw the same cues and scored the same risk.
            assert_eq!((t1.audit.cues, t1.audit.irs), (t2.audit.cues, t2.audit.irs));
            compared += 1;
        }
        if t1.outcome.done() || t2.outcome.done() {
            break;
        }
    }
    assert!(shielded > 0, "the acting layer blended its shield at least once");
    assert!(compared > 0);
}
