//! SAC gradient updates per second (criterion): 256x256 networks, batch 256 and 1024,
//! 1 and 2 threads, Pendulum's dimensions (obs 3, act 1, as Stable-Baselines3's
//! `sac_updates_per_s.py`) and a driving-sized observation (obs 91, act 2: rail-sim's
//! 72-beam LiDAR plus ego/lane/navigation features). Throughput is reported in
//! elements = updates, so criterion prints updates/s directly.
//!
//! The `hitl_update` group times SAC and HACO ([`rail_train::algo::Haco`]: two more
//! critics, the proxy rows) at the driving sizes of observation v1 (95) and v2 (523),
//! with a quarter of each batch takeover rows.
//!
//! `cargo bench -p rail-train --bench sac_update`; one case: append e.g. `-- b256/t1/obs3`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rail_train::algo::HitlConfig;
use rail_train::rng::rng_for;
use rail_train::{Batch, Sac, SacConfig};
use rand::Rng;
use std::time::Duration;

fn batch(n: usize, od: usize, ad: usize) -> Batch {
    let mut r = rng_for(0, 0);
    let mut b = Batch::with_capacity(n, od, ad);
    for v in b.obs.iter_mut().chain(b.next_obs.iter_mut()).chain(b.actions.iter_mut()).chain(b.rewards.iter_mut()) {
        *v = r.random_range(-1.0..1.0);
    }
    b
}

fn updates(c: &mut Criterion) {
    let mut g = c.benchmark_group("sac_update");
    g.sample_size(10).warm_up_time(Duration::from_secs(2)).measurement_time(Duration::from_secs(6));
    g.throughput(Throughput::Elements(1));
    for (od, ad) in [(3usize, 1usize), (91, 2)] {
        for bs in [256usize, 1024] {
            for threads in [1usize, 2] {
                let mut sac =
                    Sac::new(SacConfig { obs_dim: od, act_dim: ad, threads, ..SacConfig::default() }).unwrap();
                let b = batch(bs, od, ad);
                g.bench_function(BenchmarkId::from_parameter(format!("b{bs}/t{threads}/obs{od}")), |bench| {
                    bench.iter(|| sac.update(&b))
                });
            }
        }
    }
    g.finish();
}

fn hitl_updates(c: &mut Criterion) {
    let mut g = c.benchmark_group("hitl_update");
    g.sample_size(10).warm_up_time(Duration::from_secs(2)).measurement_time(Duration::from_secs(8));
    g.throughput(Throughput::Elements(1));
    for od in [95usize, 523] {
        for bs in [256usize, 1024] {
            for (name, hitl) in [("sac", HitlConfig::default()), ("haco", HitlConfig::haco())] {
                let cfg = SacConfig { obs_dim: od, act_dim: 2, threads: 2, hitl, ..SacConfig::default() };
                let mut sac = Sac::new(cfg).unwrap();
                let mut b = batch(bs, od, 2);
                b.agent_actions.iter_mut().zip(&b.actions).for_each(|(a, &u)| *a = -u);
                b.takeover.iter_mut().step_by(4).for_each(|t| *t = 1.0);
                g.bench_function(BenchmarkId::from_parameter(format!("{name}/b{bs}/t2/obs{od}")), |bench| {
                    bench.iter(|| sac.update(&b))
                });
            }
        }
    }
    g.finish();
}

criterion_group!(benches, updates, hitl_updates);
criterion_main!(benches);
