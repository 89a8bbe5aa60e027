//! Environment steps per second with traffic and the LiDAR on.
//!
//! `cargo bench -p rail-sim --bench env_step`
//!
//! The ego replays the expert's recorded actions of one scene (so it drives through the
//! traffic as in training, not into the first wall); the episode is reset when the
//! recording ends. The scene is checked to hold at least 20 traffic vehicles. The step is
//! measured with observation v1 (72 beams, 60 m) and v2 (240 beams, 50 m; and 72 beams);
//! the other figures with v1.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use rail_sim::{DrivingEnv, Env, SimConfig};

const SEED: u64 = 1000;

fn config() -> SimConfig {
    SimConfig { map_blocks: 5, ..SimConfig::default() }
}

fn record(env: &mut DrivingEnv, obs: &mut [f32]) -> Vec<[f32; 2]> {
    env.reset(SEED, obs);
    let mut actions = Vec::new();
    loop {
        let a = env.expert_action();
        actions.push([a.steer, a.accel]);
        if env.step(&[a.steer, a.accel], obs).done() {
            return actions;
        }
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("env");
    g.throughput(Throughput::Elements(1));
    for (name, cfg) in [
        ("step (20+ vehicles, obs v2, 240-beam LiDAR)", config().with_obs_v2()),
        ("step (20+ vehicles, obs v2, 72-beam LiDAR)", SimConfig { lidar_beams: Some(72), ..config().with_obs_v2() }),
    ] {
        let mut env = DrivingEnv::new(cfg).expect("valid config");
        let mut obs = vec![0.0f32; env.obs_dim()];
        let actions = record(&mut env, &mut obs);
        env.reset(SEED, &mut obs);
        let mut k = 0usize;
        g.bench_function(name, |b| {
            b.iter(|| {
                if k == actions.len() {
                    env.reset(SEED, &mut obs);
                    k = 0;
                }
                let out = env.step(&actions[k], &mut obs);
                k += 1;
                out.reward
            })
        });
    }
    let mut env = DrivingEnv::new(config()).expect("valid config");
    let mut obs = vec![0.0f32; env.obs_dim()];
    let actions = record(&mut env, &mut obs);
    env.reset(SEED, &mut obs);
    let vehicles = env.traffic().iter().filter(|v| v.active).count();
    assert!(vehicles >= 20, "scene {SEED} has only {vehicles} traffic vehicles");
    eprintln!(
        "scene {SEED}: {vehicles} traffic vehicles, {} objects, episode of {} steps",
        env.objects().len(),
        actions.len()
    );

    let mut k = 0usize;
    g.bench_function("step (20+ vehicles, obs v1, 72-beam LiDAR)", |b| {
        b.iter(|| {
            if k == actions.len() {
                env.reset(SEED, &mut obs);
                k = 0;
            }
            let out = env.step(&actions[k], &mut obs);
            k += 1;
            out.reward
        })
    });
    env.reset(SEED, &mut obs);
    for a in &actions[..actions.len() / 2] {
        env.step(a, &mut obs);
    }
    g.bench_function("expert_action", |b| b.iter(|| env.expert_action()));
    g.bench_function("cue_inputs", |b| b.iter(|| env.cue_inputs()));
    g.bench_function("clone", |b| b.iter(|| env.clone()));
    g.bench_function("predict_danger (10 steps)", |b| {
        b.iter(|| env.predict_danger(rail_core::Action::new(0.0, 0.0), 10))
    });
    g.bench_function("reset (same scene)", |b| b.iter(|| env.reset(SEED, &mut obs)));
    let mut seed = 0u64;
    g.bench_function("reset (new scene: map, objects, traffic)", |b| {
        b.iter_batched(
            || {
                seed += 1;
                seed
            },
            |s| env.reset(s, &mut obs),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
