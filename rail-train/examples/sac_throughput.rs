//! SAC throughput measured the way the Stable-Baselines3 peer script
//! (`sac_updates_per_s.py`) measures SB3, so the two can run back to back: Pendulum-v1,
//! 256x256 networks, warm-up `learn(1000)` (100 random steps, then one update per step),
//! then
//! (i) pure gradient updates/s: 3 repeats x 1000 updates on the filled buffer and
//! (ii) the learn loop (env step + 1 update): 3 repeats x 1000 steps; medians, as JSON.
//!
//! `cargo run --release -p rail-train --example sac_throughput -- THREADS BATCH`
use rail_train::buffer::{Replay, ReplayConfig};
use rail_train::envs::Pendulum;
use rail_train::rng::rng_for;
use rail_train::runner::off_policy::{self, RunnerConfig};
use rail_train::{Batch, Sac, SacConfig};
use std::time::Instant;

/// CPU time of this process's threads (s), from /proc: under a loaded machine this
/// shows the work per update independently of how much of a core the process got.
fn cpu_s() -> f64 {
    let mut ns = 0u64;
    if let Ok(rd) = std::fs::read_dir("/proc/self/task") {
        for t in rd.flatten() {
            if let Ok(s) = std::fs::read_to_string(t.path().join("schedstat")) {
                ns += s.split_whitespace().next().and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
            }
        }
    }
    ns as f64 * 1e-9
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let threads: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let bs: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(256);
    let mut sac = Sac::new(SacConfig { threads, ..SacConfig::default() }).expect("valid config");
    let mut replay = Replay::new(ReplayConfig::uniform(1_000_000, 3, 1)).expect("valid config");
    let mut env = Pendulum::new();
    let t0 = Instant::now();
    let warm = RunnerConfig { total_steps: 1000, batch_size: bs, ..RunnerConfig::default() };
    off_policy::train(&mut env, &mut sac, &mut replay, &warm, |_| {});
    let warm_s = t0.elapsed().as_secs_f64();
    let mut rng = rng_for(1, 0);
    let mut batch = Batch::default();
    let cap = 60.0;
    let mut cpu_per_update = Vec::new();
    let pure: Vec<f64> = (0..3)
        .map(|_| {
            let c0 = cpu_s();
            let t = Instant::now();
            let mut n = 0;
            while n < 1000 && t.elapsed().as_secs_f64() < cap {
                replay.sample(bs, &mut batch, &mut rng).expect("filled buffer");
                sac.update(&batch);
                n += 1;
            }
            cpu_per_update.push((cpu_s() - c0) / n as f64 * 1e3);
            n as f64 / t.elapsed().as_secs_f64()
        })
        .collect();
    let lp: Vec<f64> = (0..3)
        .map(|r| {
            // learning_starts 0: every step trains, on a buffer that keeps growing.
            let rc = RunnerConfig {
                total_steps: 1000,
                learning_starts: 0,
                batch_size: bs,
                seed: 10 + r,
                ..RunnerConfig::default()
            };
            let t = Instant::now();
            off_policy::train(&mut env, &mut sac, &mut replay, &rc, |_| {});
            1000.0 / t.elapsed().as_secs_f64()
        })
        .collect();
    let round = |v: &[f64]| v.iter().map(|x| (x * 10.0).round() / 10.0).collect::<Vec<_>>();
    println!(
        "{{\"impl\": \"rail-train\", \"threads\": {threads}, \"batch_size\": {bs}, \"warmup_1000_steps_s\": {:.1}, \"pure_train_updates_per_s\": {:?}, \"learn_loop_steps_per_s\": {:?}, \"median_pure_train_updates_per_s\": {:.1}, \"median_learn_loop_steps_per_s\": {:.1}, \"median_cpu_ms_per_update\": {:.2}}}",
        warm_s,
        round(&pure),
        round(&lp),
        median(pure.clone()),
        median(lp.clone()),
        median(cpu_per_update)
    );
}
