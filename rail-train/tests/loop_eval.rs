//! Train into a run directory, evaluate its checkpoint nominal and under attack.

use rail_sim::SimConfig;
use rail_train::cli::eval::eval_in;
use rail_train::cli::train::train_in;
use rail_train::eval::EvalConfig;
use rail_train::metrics::EvalReport;
use rail_train::rail_loop::{LoopConfig, RailTrainer};
use rail_train::run_dir::RunDir;

#[test]
fn train_checkpoint_and_evaluate_every_setting() {
    let cfg = LoopConfig {
        seed: 5,
        steps: 150,
        learning_starts: 50,
        batch: 16,
        hidden: vec![16, 16],
        replay_capacity: 500,
        checkpoint_every: 60,
        window_steps: 50,
        ood_calibration_scenes: 2,
        sim: SimConfig { horizon: 80, ..SimConfig::haco() },
        ..LoopConfig::default()
    };
    let root = std::env::temp_dir().join(format!("rail-loop-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let dir = RunDir::create(&root).unwrap();
    dir.write_config(&cfg).unwrap();
    let t = train_in(&dir, RailTrainer::new(cfg).unwrap(), true).unwrap();
    let counters = t.counters();
    assert_eq!(counters.env_steps, 150);
    // Progress lines: one per finished episode.
    let lines = std::fs::read_to_string(dir.file("metrics.jsonl")).unwrap().lines().count() as u64;
    assert_eq!(lines, counters.episodes);
    assert!(dir.latest_checkpoint().unwrap().unwrap().ends_with("step-00000150"));

    let ecfg =
        EvalConfig { scenes: 2, attacks: vec!["none".into(), "can".into(), "spoof".into()], ..EvalConfig::default() };
    let rep = eval_in(&dir, &ecfg, true).unwrap();
    let names: Vec<&str> = rep.settings.iter().map(|s| s.setting.as_str()).collect();
    assert_eq!(names, ["nominal", "can", "spoof", "agent-alone", "policy-alone"]);
    assert_eq!(rep.training_data_usage, 150);
    assert_eq!(rep.training, counters);
    for s in &rep.settings {
        assert_eq!(s.episodes, 2);
        assert_eq!(s.per_episode[0].seed, 1000, "held-out test scenes");
        assert!((0.0..=1.0).contains(&s.tsr) && (0.0..=1.0).contains(&s.dr) && (0.0..=1.0).contains(&s.airs));
        assert!(s.mean_steps <= 80.0);
    }
    assert_eq!(rep.setting("agent-alone").unwrap().takeover_rate, 0.0, "no human, no takeover");
    let alone = rep.setting("policy-alone").unwrap();
    assert_eq!((alone.takeover_rate, alone.airs), (0.0, 0.0), "no human and no safety layer (no IRS)");
    // Training wrote one diagnostics window per `window_steps` (here 50).
    let windows = rail_train::cli::report::read_windows(&dir).unwrap();
    assert_eq!(windows.iter().map(|w| w.end_step).collect::<Vec<_>>(), [50, 100, 150]);
    assert!(windows.iter().all(|w| w.steps == 50 && (0.0..=1.0).contains(&w.human_share)));
    assert_eq!(rep.setting("nominal").unwrap().dra, None, "no burst without an attack");
    // Written as JSON and readable back.
    let back: EvalReport = serde_json::from_str(&std::fs::read_to_string(dir.file("eval.json")).unwrap()).unwrap();
    assert_eq!(back, rep);
    // Evaluation is deterministic.
    assert_eq!(eval_in(&dir, &ecfg, true).unwrap(), rep);
    let _ = std::fs::remove_dir_all(&root);
}
