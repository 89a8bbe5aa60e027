//! Fit rail-core to a LiDAR and to logged incidents: the OOD model from clean scans and
//! the Noisy-OR IRS weights from (cue vector, incident) pairs.
//!
//! ```text
//! cargo run --release --example calibrate                       # synthetic scans, model in a temp dir
//! cargo run --release --example calibrate -- --sim              # rail-sim scans (expert driving)
//! cargo run --release --example calibrate -- [--sim] ood.railood  # model saved here
//! ```
//!
//! By default the scans are synthetic (rail-std's seeded correlated-Gaussian LiDAR).
//! With `--sim` they come from the simulator: the privileged expert drives the training
//! scenes (fit), the validation scenes (threshold) and the test scenes (fresh clean
//! scans for the false-positive rate), all disjoint. Both runs are deterministic.

use rail_core::{OodModel, RailConfig};
use rail_sim::attack::{AttackConfig, AttackKind, AttackModel};
use rail_sim::{DrivingEnv, Env, Scenes, SimConfig, OBS_DIM};
use rail_std::config::{self, ConfigFile, OodSection};
use rail_std::model_file;
use rail_std::ood::{CalibrationOptions, CalibrationReport, OodCalibration};
use rail_std::synth::SyntheticLidar;
use rail_std::weights::{fit_weights, IncidentSample, WeightFitOptions};
use std::path::PathBuf;

const N: usize = 72;

/// Clean scans from the expert driving `scenes` of a split, every `stride`-th tick (10 Hz
/// scans a tick apart are nearly identical), at most `per_scene` per scene.
fn sim_scans(env: &mut DrivingEnv, split: Scenes, scenes: u64, per_scene: usize, stride: usize) -> Vec<[f32; N]> {
    let mut obs = vec![0.0f32; OBS_DIM];
    let mut out = Vec::new();
    for i in 0..scenes {
        env.reset(split.seed(i), &mut obs);
        let mut taken = 0;
        for t in 0.. {
            if t % stride == 0 {
                out.push(env.cue_inputs().ranges);
                taken += 1;
            }
            let a = env.expert_action();
            if taken >= per_scene || env.step_action(a, Some(&mut obs)).done() {
                break;
            }
        }
    }
    out
}

/// Scans the attacker actually tampered with, while the expert drives `scenes` test scenes.
fn attacked_scans(
    env: &mut DrivingEnv,
    kind: AttackKind,
    scenes: u64,
) -> Result<Vec<[f32; N]>, Box<dyn std::error::Error>> {
    let mut atk = AttackModel::new(AttackConfig::of(kind))?;
    let mut obs = vec![0.0f32; OBS_DIM];
    let mut out = Vec::new();
    for i in 0..scenes {
        let seed = Scenes::test().seed(i);
        env.reset(seed, &mut obs);
        atk.reset(seed);
        loop {
            if atk.apply_sensors(env) {
                out.push(env.cue_inputs().ranges);
            }
            let a = env.expert_action();
            if env.step_action(a, None).done() {
                break;
            }
        }
    }
    Ok(out)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let sim = args.iter().any(|a| a == "--sim");
    let out = match args.iter().find(|a| !a.starts_with("--")) {
        Some(p) => PathBuf::from(p),
        None => {
            let dir = std::env::temp_dir().join(format!("rail-calibrate-{}", std::process::id()));
            std::fs::create_dir_all(&dir)?;
            dir.join("ood.railood")
        }
    };

    // 1. OOD model. Training scans go through two shards fitted separately and merged,
    //    as a fleet of recorders would.
    let mut lidar = SyntheticLidar::<N>::new(2026);
    let (train, heldout, fresh) = if sim {
        let mut env = DrivingEnv::new(SimConfig::default())?;
        let train = sim_scans(&mut env, Scenes::train(), 50, 300, 2);
        let heldout = sim_scans(&mut env, Scenes::validation(), 50, 150, 3);
        let fresh = sim_scans(&mut env, Scenes::test(), 100, 60, 5);
        println!("simulator scans: {} train, {} validation, {} test\n", train.len(), heldout.len(), fresh.len());
        (train, heldout, fresh)
    } else {
        let mut take = |n: usize| -> Vec<[f32; N]> { (0..n).map(|_| lidar.scan()).collect() };
        (take(8000), take(4000), take(4000))
    };
    let mut shards = [OodCalibration::<N>::new(), OodCalibration::<N>::new()];
    for (i, s) in train.iter().enumerate() {
        shards[i % 2].update(s)?;
    }
    let [mut cal, other] = shards;
    cal.merge(&other);
    let opts = CalibrationOptions { target_fpr: 0.01, ..Default::default() };
    let (model, mut report) = cal.finish(&heldout, &opts)?;

    // Fresh clean scans (never seen by the fit) and spoofed copies of them.
    let fpr_fresh = CalibrationReport::detection_rate(&model, &fresh);
    let spoof = |width: usize, range: f32| -> Vec<[f32; N]> {
        fresh.iter().enumerate().map(|(i, s)| SyntheticLidar::spoof_sector(s, (i * 7) % N, width, range)).collect()
    };
    report.measure_shifted(&model, &spoof(3, 0.05));
    print!("{report}");
    println!("  FPR fresh clean    {fpr_fresh:.4} ({} scans not used in the fit)", fresh.len());
    println!("\nDetection rate by spoof (phantom object over a sector):");
    for (width, range) in [(1, 0.05), (2, 0.05), (3, 0.05), (6, 0.3), (12, 0.5)] {
        let d = CalibrationReport::detection_rate(&model, &spoof(width, range));
        println!("  {width:>2} beams ({:>3} deg) at {:>4.1} m   {d:.4}", width * 5, range * 60.0);
    }

    if sim {
        // The trade-off: a lower threshold catches more tampered scans and flags more clean ones.
        println!("\nrail-sim attacks on the test scenes (scans the attacker tampered with), by target FPR:");
        let mut env = DrivingEnv::new(SimConfig::default())?;
        let kinds = [AttackKind::LidarSpoof, AttackKind::LidarMask, AttackKind::LidarBlind, AttackKind::SensorFreeze];
        let mut attacked = Vec::new();
        for kind in kinds {
            attacked.push(attacked_scans(&mut env, kind, 40)?);
        }
        print!("  target FPR  test FPR");
        kinds.iter().zip(&attacked).for_each(|(k, a)| print!("  {:>6} ({})", k.name(), a.len()));
        println!();
        for target_fpr in [0.01, 0.05, 0.1, 0.2] {
            let (m, _) = cal.finish(&heldout, &CalibrationOptions { target_fpr, ..opts })?;
            print!("  {target_fpr:>10.2}  {:>8.4}", CalibrationReport::detection_rate(&m, &fresh));
            kinds.iter().zip(&attacked).for_each(|(k, a)| {
                let w = k.name().len() + format!("{}", a.len()).len() + 3;
                print!("  {:>w$.4}", CalibrationReport::detection_rate(&m, a));
            });
            println!();
        }
    }

    model_file::save(&out, &model)?;
    let back: OodModel<N> = model_file::load(&out)?;
    assert_eq!(back, model, "the file format is bit-exact");
    println!("\nsaved {} ({} bytes), reloaded bit for bit", out.display(), std::fs::metadata(&out)?.len());

    // A config file that uses it (relative path, next to the model).
    let cfg_path = out.with_file_name("rail.toml");
    let mut file = ConfigFile::default();
    file.ood = OodSection::file(out.file_name().unwrap_or_default());

    // 2. IRS weights from logged incidents. Synthetic here: incidents drawn from the
    //    Noisy-OR with known weights, which the fit should recover.
    let truth = [0.2f64, 0.5, 0.3];
    let mut rng = rand_lite(7);
    let samples: Vec<IncidentSample> = (0..40_000)
        .map(|_| {
            let c = [rng(), rng(), rng()].map(|x| x as f32);
            let p = 1.0 - (0..3).map(|i| 1.0 - truth[i] * f64::from(c[i])).product::<f64>();
            IncidentSample { cues: c, incident: rng() < p }
        })
        .collect();
    let fit = fit_weights(&samples, &WeightFitOptions::default())?;
    println!(
        "\nIRS weights: true {truth:?}, fitted [{:.3}, {:.3}, {:.3}] in {} iterations",
        fit.weights[0], fit.weights[1], fit.weights[2], fit.iterations
    );
    println!(
        "  mean log-likelihood {:.5} (paper defaults 0.3/0.4/0.3: {:.5}), {} incidents in {} samples",
        fit.log_likelihood, fit.log_likelihood_default, fit.incidents, fit.samples
    );
    file.rail.weights = fit.weights;

    config::save(&cfg_path, &file)?;
    let loaded = config::load(&cfg_path)?;
    assert_eq!(loaded.config.ood, model);
    assert_ne!(loaded.config.weights, RailConfig::<N>::default().weights);
    println!("wrote {} (OOD model by path, fitted weights); it loads and validates", cfg_path.display());
    Ok(())
}

/// A tiny seeded uniform generator, so the example needs no extra dependency.
fn rand_lite(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    move || {
        // xorshift64*
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        (s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}
