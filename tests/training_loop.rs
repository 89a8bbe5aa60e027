//! The whole loop across the crates: rail-sim's simulator and simulated human,
//! rail-core's controller and rail-train's learner, trained for a few hundred steps on
//! tiny networks under CAN injection. What must hold: the counters agree with each other,
//! with the episodes reported and with what the replay stored; the human's takeovers are
//! recorded; the controller is stepped exactly once per tick; the same seed gives the
//! same run, another seed another.

use rail::sim::SimConfig;
use rail::train::rail_loop::{LoopConfig, RailTrainer, TrainProgress};

fn config(seed: u64) -> LoopConfig {
    LoopConfig {
        seed,
        steps: 300,
        learning_starts: 50,
        batch: 16,
        hidden: vec![16, 16],
        lr: 1e-3,
        replay_capacity: 1_000,
        checkpoint_every: 0,
        ood_calibration_scenes: 2,
        attack: "can".into(),
        // Short episodes, so 300 steps cross several episode boundaries.
        sim: SimConfig { horizon: 70, ..SimConfig::haco() },
        ..LoopConfig::default()
    }
}

/// Train `cfg.steps` steps; the trainer and every episode's progress report.
fn train(cfg: LoopConfig) -> (RailTrainer, Vec<TrainProgress>) {
    let steps = cfg.steps;
    let mut t = RailTrainer::new(cfg).unwrap();
    let mut reports = Vec::new();
    t.run_until(steps, |_| true, |_, p| reports.push(p.clone())).unwrap();
    (t, reports)
}

#[test]
fn a_few_hundred_steps_keep_every_count_consistent() {
    let (t, reports) = train(config(7));
    let c = t.counters();
    assert_eq!(c.env_steps, 300);
    assert_eq!(c.episodes, reports.len() as u64, "one progress report per finished episode");
    assert!(c.episodes >= 3, "70-tick episodes: {} finished in 300 steps", c.episodes);
    assert_eq!(c.updates, 300 - 50, "one update per step after learning_starts");

    // The controller advanced exactly once per tick (no dry run left behind, no
    // double step on a takeover), over every episode of the run.
    assert_eq!(u64::from(t.world.rail().state().tick()), c.env_steps);

    // The episode reports add up to the counters at each report.
    let mut ticks = 0u64;
    let mut takeover_ticks = 0u64;
    for p in &reports {
        ticks += u64::from(p.episode_steps);
        takeover_ticks += u64::from(p.episode_takeover_ticks);
        assert_eq!(p.counters.env_steps, ticks, "episode lengths sum to the step counter");
        assert!((0.0..=1.0).contains(&p.episode_airs));
    }
    assert!(takeover_ticks <= c.takeover_ticks, "the unfinished episode may add more");

    // The replay holds one row per step whose flags agree with the counters.
    assert_eq!(t.replay.pushed(), 300);
    let (mut takeover, mut starts, mut shield, mut burst) = (0u64, 0u64, 0u64, 0u64);
    for i in 0..t.replay.len() {
        let f = t.replay.annotation(i).flags;
        takeover += u64::from(f.takeover);
        starts += u64::from(f.takeover_start);
        shield += u64::from(f.shield_active);
        burst += u64::from(f.attack_active);
        assert!(!f.takeover_start || f.takeover, "a takeover starts on a takeover tick");
    }
    assert_eq!((takeover, starts, shield), (c.takeover_ticks, c.takeovers, c.shield_ticks));
    // An untrained policy drives badly: the simulated human takes over, more than once.
    assert!(c.takeovers >= 2 && c.takeover_ticks > c.takeovers, "takeovers {c:?}");
    assert!(burst > 0, "the CAN bursts fall inside the run");
    assert!(c.successes <= c.episodes);
}

#[test]
fn the_same_seed_gives_the_same_run_and_another_seed_another() {
    let (a, ra) = train(config(11));
    let (b, rb) = train(config(11));
    assert_eq!(a.counters(), b.counters());
    assert_eq!(format!("{ra:?}"), format!("{rb:?}"), "progress reports, bit for bit");
    assert_eq!(a.agent.actor(), b.agent.actor());
    assert_eq!(a.world.rail().state().bandit().theta(), b.world.rail().state().bandit().theta());
    let (c, rc) = train(config(12));
    assert_ne!(format!("{ra:?}"), format!("{rc:?}"), "the seed matters");
    assert_ne!(a.agent.actor(), c.agent.actor());
}
