//! Train into a run directory, evaluate its checkpoint nominal and under attack.

use rail_sim::SimConfig;
use rail_train::cli::eval::{eval_checkpoint, eval_in, CheckpointChoice};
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
        checkpoint_every: 30,
        window_steps: 50,
        ood_calibration_scenes: 2,
        sim: SimConfig { horizon: 40, ..SimConfig::haco() },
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
        assert!(s.mean_steps <= 40.0);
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

    // Every checkpoint keeps its policy; only the two newest keep the replay buffer.
    let cks = dir.checkpoints().unwrap();
    let names: Vec<_> = cks.iter().map(|p| p.file_name().unwrap().to_str().unwrap().to_string()).collect();
    assert!(names.len() >= 3 && names.last().unwrap() == "step-00000150", "{names:?}");
    let replay = |p: &std::path::PathBuf| p.join(rail_train::run_dir::REPLAY_FILE).exists();
    assert_eq!(cks.iter().map(replay).collect::<Vec<_>>(), [vec![false; names.len() - 2], vec![true; 2]].concat());
    // The best on the validation split: one score per checkpoint, the chosen one among
    // the best, its test report written beside eval.json, which stays as it was.
    let choice = CheckpointChoice::BestVal(2);
    let best = eval_checkpoint(&dir, &choice, &ecfg, &choice.default_output(), true).unwrap();
    let sel = best.selection.clone().unwrap();
    assert_eq!((sel.rule.as_str(), sel.val_scenes), ("best-val", 2));
    assert_eq!(sel.candidates.iter().map(|c| c.checkpoint.clone()).collect::<Vec<_>>(), names);
    let top = sel.candidates.iter().map(|c| c.tsr).fold(0.0, f64::max);
    let chosen = sel.candidates.iter().find(|c| c.checkpoint == sel.checkpoint).unwrap();
    assert_eq!(chosen.tsr, top);
    assert!(sel.candidates.iter().rev().take_while(|c| c.checkpoint != sel.checkpoint).all(|c| c.tsr < top));
    let written: EvalReport =
        serde_json::from_str(&std::fs::read_to_string(dir.file("eval-best-val.json")).unwrap()).unwrap();
    assert_eq!(written, best);
    let latest: EvalReport = serde_json::from_str(&std::fs::read_to_string(dir.file("eval.json")).unwrap()).unwrap();
    assert_eq!((latest, rep.selection.clone()), (rep.clone(), None));
    // A named checkpoint, and one that does not exist.
    let first = CheckpointChoice::Named(names[0].clone());
    let r = eval_checkpoint(&dir, &first, &ecfg, &first.default_output(), true).unwrap();
    assert_eq!(r.selection.unwrap().checkpoint, names[0]);
    assert!(dir.file(&format!("eval-{}.json", names[0])).exists());
    let err = eval_checkpoint(&dir, &CheckpointChoice::Named("step-99".into()), &ecfg, "x.json", true).unwrap_err();
    assert!(err.to_string().contains("no complete checkpoint named step-99"), "{err}");

    // Without RAIL's layer (a method that has none): the human still supervises, the
    // attack still acts, nothing reports an IRS, and there is no separate agent-alone.
    let bare = EvalConfig { layer: false, ..ecfg.clone() };
    let r = eval_in(&dir, &bare, true).unwrap();
    let names: Vec<&str> = r.settings.iter().map(|s| s.setting.as_str()).collect();
    assert_eq!(names, ["nominal", "can", "spoof", "policy-alone"]);
    assert!(r.settings.iter().all(|s| s.airs == 0.0), "no layer, no IRS");
    assert_eq!(r.setting("policy-alone"), rep.setting("policy-alone"), "the policy alone is the same run");
    let can = r.setting("can").unwrap();
    assert!(can.per_episode.iter().any(|e| e.burst_ticks > 0), "the attack acts without the layer");
    let _ = std::fs::remove_dir_all(&root);
}
