//! `rail experiment` end to end through the real binary: the quick Table I runs its jobs
//! as child processes, skips them once done, resumes a killed one from its checkpoint to
//! the same result, and builds its tables from whatever run directories exist.

use std::path::{Path, PathBuf};
use std::process::Command;

fn rail(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_rail")).args(args).output().expect("run rail");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "rail {args:?} failed:\n{text}");
    text
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn table(root: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&root.join("quick/table1/table.json"))).unwrap()
}

#[test]
fn the_quick_table1_runs_resumes_and_fills_only_what_exists() {
    let root: PathBuf = std::env::temp_dir().join(format!("rail-experiment-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let r = root.to_str().unwrap();

    let plan = rail(&["experiment", "table1", "--quick", "--root", r, "--plan"]);
    assert!(plan.contains("7 jobs (0 done)") && plan.contains("rail-seed0") && plan.contains("Fresh"), "{plan}");
    assert!(!root.join("quick/runs").exists(), "--plan runs nothing");

    let out = rail(&["experiment", "table1", "--quick", "--root", r, "--jobs", "2", "--quiet"]);
    assert!(out.contains("| Risk-Aware HITL | RAIL (Ours) | 1 |"), "{out}");
    let rows = table(&root);
    let row = |label: &str| rows.as_array().unwrap().iter().find(|x| x["label"] == label).unwrap().clone();
    for label in ["RAIL (Ours)", "RAIL (Ours) policy alone", "HACO"] {
        let x = row(label);
        assert_eq!(x["status"]["found"], serde_json::json!([0]), "{label}");
        assert_eq!(x["tdu"]["values"].as_array().unwrap().len(), 1, "{label}");
        let tsr = x["tsr"]["mean"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&tsr), "{label}");
    }
    assert_eq!(row("RAIL (Ours)")["setting"], "agent-alone");
    assert_eq!(row("HACO")["setting"], "policy-alone");
    assert_eq!(row("CQL")["status"], serde_json::json!({"kind": "not_implemented", "issue": 17}));
    assert!(row("CQL")["tsr"].is_null(), "a missing method has no numbers");
    // The baselines train without the human from their own presets, on-policy ones too.
    for label in ["SAC-RS", "PPO-RS", "SAC-Lag", "PPO-Lag", "CPO"] {
        assert_eq!(row(label)["status"]["found"], serde_json::json!([0]), "{label}");
    }
    let rail_dir = root.join("quick/runs/rail-seed0");
    let first = read(&rail_dir.join("eval-table1.json"));
    assert!(first.contains("\"rule\": \"best-val\""), "Table I evaluates the best validation checkpoint");
    assert!(read(&root.join("quick/logs/table1-rail-seed0.log")).contains("trained 300 steps"));

    // Done jobs are skipped.
    let again = rail(&["experiment", "table1", "--quick", "--root", r, "--plan"]);
    assert!(again.contains("7 jobs (7 done)"), "{again}");

    // A job killed in training: its latest checkpoint is an earlier one and it has no
    // evaluation yet. It resumes from there and ends where it ended.
    let ck = rail_dir.join("checkpoints");
    let mut names: Vec<String> = std::fs::read_dir(&ck)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("step-"))
        .collect();
    names.sort();
    let earlier = &names[names.len() - 2];
    std::fs::write(ck.join("latest"), earlier).unwrap();
    std::fs::remove_dir_all(ck.join(names.last().unwrap())).unwrap();
    std::fs::remove_file(rail_dir.join("eval-table1.json")).unwrap();
    let plan = rail(&["experiment", "table1", "--quick", "--root", r, "--plan"]);
    assert!(plan.contains("Training { env_steps:"), "{plan}");
    rail(&["experiment", "table1", "--quick", "--root", r, "--quiet"]);
    assert_eq!(read(&rail_dir.join("eval-table1.json")), first, "the resumed job reproduces its result");
    assert!(read(&root.join("quick/logs/table1-rail-seed0.log")).contains("resuming"));

    // A run directory held by another job is refused, not trained twice.
    std::fs::remove_file(rail_dir.join("eval-table1.json")).unwrap();
    std::fs::write(root.join("quick/runs/rail-seed0.lock"), "pid 1 on elsewhere").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rail"))
        .args(["experiment", "table1", "--quick", "--root", r, "--job", "rail-seed0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("held by another job (pid 1 on elsewhere)"));
    std::fs::remove_file(root.join("quick/runs/rail-seed0.lock")).unwrap();
    // A lock left by a killed job of this host (its process is gone) is taken over.
    let host = std::fs::read_to_string("/etc/hostname").map(|s| s.trim().to_string()).unwrap_or("this host".into());
    if std::path::Path::new("/proc").is_dir() {
        std::fs::write(root.join("quick/runs/rail-seed0.lock"), format!("pid 4294967 on {host}")).unwrap();
        rail(&["experiment", "table1", "--quick", "--root", r, "--job", "rail-seed0"]);
        assert!(!root.join("quick/runs/rail-seed0.lock").exists(), "the job releases the lock it took over");
        std::fs::remove_file(rail_dir.join("eval-table1.json")).unwrap();
    }

    // Tables only: built from what exists, now without RAIL's evaluation.
    rail(&["experiment", "table1", "--quick", "--root", r, "--tables-only"]);
    let rows = table(&root);
    let rail_row = rows.as_array().unwrap().iter().find(|x| x["label"] == "RAIL (Ours)").unwrap();
    assert_eq!(rail_row["status"]["missing"], serde_json::json!([0]));
    assert!(rail_row["tsr"].is_null());

    // Figure 3 reads the training runs Table I made.
    let out = rail(&["experiment", "curves", "--quick", "--root", r, "--quiet"]);
    assert!(out.contains("| HACO | 1 |"), "{out}");
    let curves: serde_json::Value = serde_json::from_str(&read(&root.join("quick/curves/curves.json"))).unwrap();
    let haco = curves.as_array().unwrap().iter().find(|c| c["method"] == "haco").unwrap();
    assert_eq!(haco["steps"], serde_json::json!([50, 100, 150, 200, 250, 300]));
    assert!(read(&root.join("quick/curves/curves.svg")).contains("takeover rate"));

    // Table IV: one run per variant; the full method is Table I's run, evaluated again.
    let out = rail(&["experiment", "ablations", "--quick", "--root", r, "--quiet"]);
    assert!(out.contains("| w/o TTC cue | 1 |") && out.contains("| RAIL (full) | 1 |"), "{out}");
    assert!(root.join("quick/runs/rail-no-ttc-seed0/eval-ablation.json").is_file());
    assert!(root.join("quick/runs/rail-seed0/eval-ablation.json").is_file());
    assert!(!root.join("quick/runs/rail--seed0").exists());
    let no_ttc: serde_json::Value =
        serde_json::from_str(&read(&root.join("quick/runs/rail-no-ttc-seed0/config.json"))).unwrap();
    assert_eq!(no_ttc["layer"]["weights"]["ttc"], 0.0);

    // Figure 4: one traced episode per attack of the first seed's RAIL run.
    let out = rail(&["experiment", "cues", "--quick", "--root", r, "--quiet"]);
    assert!(out.contains("| can | ") && out.contains("| spoof | "), "{out}");
    let traces: serde_json::Value = serde_json::from_str(&read(&root.join("quick/cues/cues.json"))).unwrap();
    assert_eq!(traces[0]["scene"], 1000);
    assert!(traces[1]["ticks"].as_array().unwrap().iter().any(|t| t["burst"] == true), "the spoof bursts");
    assert!(read(&root.join("quick/cues/cues-spoof.svg")).contains("cue risks"));

    // What a repository commits: the tables and each run's small files, no checkpoints.
    let results = root.join("results");
    let out = rail(&["experiment", "ablations", "--quick", "--root", r, "--results", results.to_str().unwrap()]);
    assert!(out.contains("copied"), "{out}");
    assert_eq!(read(&results.join("ablations/table.md")), read(&root.join("quick/ablations/table.md")));
    assert!(results.join("runs/rail-no-ttc-seed0/eval-ablation.json").is_file());
    assert!(results.join("runs/rail-seed0/windows.jsonl").is_file());
    assert!(!results.join("runs/rail-seed0/checkpoints").exists());
    let _ = std::fs::remove_dir_all(&root);
}
