//! Resume across the crates, bit for bit: a run stopped at an episode boundary,
//! checkpointed into a run directory, dropped and resumed from disk ends exactly where
//! the uninterrupted run ends (counters, networks, replay, the controller's whole state)
//! and its final checkpoint evaluates to the same report.

use rail::sim::SimConfig;
use rail::train::algo::Sac;
use rail::train::cli::eval::eval_in;
use rail::train::eval::EvalConfig;
use rail::train::rail_loop::{LoopConfig, RailTrainer};
use rail::train::run_dir::RunDir;

const TOTAL: u64 = 260;

fn config() -> LoopConfig {
    LoopConfig {
        seed: 21,
        steps: TOTAL,
        learning_starts: 40,
        batch: 16,
        hidden: vec![16, 16],
        lr: 1e-3,
        replay_capacity: 1_000,
        checkpoint_every: 0,
        ood_calibration_scenes: 2,
        attack: "spoof".into(),
        sim: SimConfig { horizon: 60, ..SimConfig::haco() },
        ..LoopConfig::default()
    }
}

fn run_dir(name: &str) -> RunDir {
    let root = std::env::temp_dir().join(format!("rail-top-resume-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let dir = RunDir::create(&root).unwrap();
    dir.write_config(&config()).unwrap();
    dir
}

#[test]
fn a_resumed_run_equals_the_uninterrupted_one() {
    // Uninterrupted, noting the first episode boundary after 100 steps.
    let mut full = RailTrainer::new(config()).unwrap();
    let mut boundary = None;
    full.run_until(
        TOTAL,
        |_| true,
        |t, _| {
            if boundary.is_none() && t.counters().env_steps >= 100 {
                boundary = Some(t.counters().env_steps);
            }
        },
    )
    .unwrap();
    let boundary = boundary.expect("an episode ends between 100 and 260 steps");
    assert!(boundary < TOTAL, "the resumed part is not empty");

    // Interrupted at that boundary, checkpointed, dropped.
    let dir = run_dir("interrupted");
    let mut first = RailTrainer::new(config()).unwrap();
    first.run_until(TOTAL, |t| t.counters().env_steps < boundary, |_, _| {}).unwrap();
    assert!(first.at_episode_boundary());
    let ck = dir.save_checkpoint(&first).unwrap();
    let rail_at_stop = format!("{:?}", first.world.rail().state());
    drop(first);

    // Resumed from disk: the controller comes back as it was, then the run goes on.
    let mut resumed = dir.resume::<Sac>(dir.read_config().unwrap(), &ck).unwrap();
    assert_eq!(resumed.counters().env_steps, boundary);
    assert_eq!(format!("{:?}", resumed.world.rail().state()), rail_at_stop, "controller state restored");
    resumed.run_until(TOTAL, |_| true, |_, _| {}).unwrap();

    assert_eq!(resumed.counters(), full.counters());
    assert_eq!(resumed.agent.actor(), full.agent.actor(), "the networks learnt the same");
    assert_eq!(resumed.replay.len(), full.replay.len());
    for i in 0..full.replay.len() {
        assert_eq!(resumed.replay.annotation(i), full.replay.annotation(i), "replay row {i}");
    }
    assert_eq!(format!("{:?}", resumed.world.rail().state()), format!("{:?}", full.world.rail().state()));

    // Both final checkpoints evaluate identically (deterministic actor, the controller
    // restored from each checkpoint, nominal and under attack).
    let other = run_dir("uninterrupted");
    dir.save_checkpoint(&resumed).unwrap();
    other.save_checkpoint(&full).unwrap();
    let ecfg = EvalConfig { scenes: 2, attacks: vec!["none".into(), "can".into()], ..EvalConfig::default() };
    let a = eval_in(&dir, &ecfg, true).unwrap();
    let b = eval_in(&other, &ecfg, true).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.training.env_steps, TOTAL);
    let _ = std::fs::remove_dir_all(dir.path());
    let _ = std::fs::remove_dir_all(other.path());
}
