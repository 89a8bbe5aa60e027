//! SAC on Pendulum-v1: a short run must clearly beat a random policy, and the trained
//! actor exported to rail-core must act like the trained one.

use rail_sim::Env;
use rail_train::buffer::{Replay, ReplayConfig};
use rail_train::envs::Pendulum;
use rail_train::export::{export_actor, load_actor_checkpoint};
use rail_train::rng::rng_for;
use rail_train::runner::off_policy::{self, RunnerConfig};
use rail_train::runner::{evaluate, evaluate_with, mean};
use rail_train::{Sac, SacConfig};
use rand::Rng;

fn train(hidden: usize, steps: u64, batch: usize, seed: u64) -> Sac {
    let mut sac = Sac::new(SacConfig { hidden: vec![hidden, hidden], seed, ..SacConfig::default() }).unwrap();
    let mut replay = Replay::new(ReplayConfig::uniform(steps as usize, 3, 1)).unwrap();
    let rc = RunnerConfig { total_steps: steps, batch_size: batch, seed, ..RunnerConfig::default() };
    let report = off_policy::train(&mut Pendulum::new(), &mut sac, &mut replay, &rc, |_| {});
    assert_eq!(report.updates, steps - rc.learning_starts);
    sac
}

fn random_return(episodes: u64) -> f32 {
    let mut rng = rng_for(99, 0);
    mean(&evaluate_with(&mut Pendulum::new(), episodes, 7, |_, a| a[0] = rng.random_range(-1.0..=1.0)))
}

/// Observations of one deterministic episode of `sac`.
fn record(sac: &mut Sac, seed: u64) -> Vec<[f32; 3]> {
    let mut env = Pendulum::new();
    let mut obs = [0.0f32; 3];
    let mut next = [0.0f32; 3];
    let mut a = [0.0f32; 1];
    let mut rng = rng_for(0, 0);
    env.reset(seed, &mut obs);
    let mut out = vec![obs];
    loop {
        sac.act(&obs, true, &mut rng, &mut a);
        let o = env.step(&a, &mut next);
        obs = next;
        out.push(obs);
        if o.done() {
            break out;
        }
    }
}

#[test]
fn short_sac_run_clearly_beats_a_random_policy() {
    let mut sac = train(64, 4_000, 128, 0);
    let trained = mean(&evaluate(&mut Pendulum::new(), &mut sac, 5, 0));
    let random = random_return(5);
    assert!(random < -900.0, "random policy return {random}");
    assert!(trained > -700.0 && trained > random + 400.0, "trained {trained} vs random {random}");

    // The exported actor acts like the trained one on the states it visits.
    let actor = export_actor::<3, 64, 1>(&sac).unwrap();
    let mut rng = rng_for(0, 0);
    let mut a = [0.0f32; 1];
    let recorded = record(&mut sac, 123);
    assert_eq!(recorded.len(), 201);
    for obs in &recorded {
        sac.act(obs, true, &mut rng, &mut a);
        let e = actor.act(obs);
        assert!((a[0] - e[0]).abs() <= 1e-5, "obs {obs:?}: trained {} vs exported {}", a[0], e[0]);
    }
}

#[test]
fn full_size_actor_exports_and_loads_from_a_checkpoint() {
    // 256x256, briefly trained so the weights are not the initial ones.
    let mut sac = train(256, 400, 64, 1);
    let dir = std::env::temp_dir().join(format!("rail-train-export-{}", std::process::id()));
    let path = dir.join("ckpt.safetensors");
    sac.save(&path).unwrap();
    let from_sac = export_actor::<3, 256, 1>(&sac).unwrap();
    let from_file = load_actor_checkpoint::<3, 256, 1>(&path).unwrap();
    assert!(*from_sac == *from_file);
    let mut rng = rng_for(0, 0);
    let mut a = [0.0f32; 1];
    for obs in record(&mut sac, 5) {
        sac.act(&obs, true, &mut rng, &mut a);
        assert!((a[0] - from_file.act(&obs)[0]).abs() <= 1e-5);
    }
    assert!(load_actor_checkpoint::<3, 128, 1>(&path).is_err());
}

/// SAC's acceptance check: 20,000 steps, seeds 0-2, SB3's settings, mean
/// evaluation return over 10 episodes better than -200. Takes several minutes; run with
/// `cargo test --release -p rail-train --test pendulum -- --ignored` (or `rail pendulum`).
#[test]
#[ignore]
fn full_pendulum_check_beats_minus_200() {
    let returns: Vec<f32> = (0..3)
        .map(|seed| {
            let mut sac = train(256, 20_000, 256, seed);
            let r = mean(&evaluate(&mut Pendulum::new(), &mut sac, 10, seed));
            eprintln!("seed {seed}: {r:.1}");
            r
        })
        .collect();
    assert!(mean(&returns) > -200.0, "{returns:?}");
}
