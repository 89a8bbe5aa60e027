//! Latency of one `Rail::step` (72 beams, 9 arms) and of each stage.
//!
//! `cargo bench -p rail-core --bench step`; add `RUSTFLAGS="-C target-cpu=native"` to
//! let the whitening product use the host's full vector width.

use criterion::{criterion_group, criterion_main, Criterion};
use rail_core::bandit::BanditState;
use rail_core::shield::{ShieldContext, ShieldSet, StandardShields};
use rail_core::{noisy_or, BanditConfig, CurvatureCue, Rail, RailConfig, TtcCue};
use std::hint::black_box;

#[path = "../examples/scene/mod.rs"]
mod scene;
use scene::{dense_model, inputs};

fn bench(c: &mut Criterion) {
    let cfg = RailConfig::<72> { ood: dense_model(), ..RailConfig::default() };
    let mut g = c.benchmark_group("step");
    for (name, risky) in [("nominal", false), ("engaged", true)] {
        let mut rail: Box<Rail> = Box::new(Rail::new(cfg.clone()).unwrap());
        let inp = inputs(risky);
        // Warm into the regime (EMA and rate limiter settled).
        for _ in 0..50 {
            rail.step(&inp);
            rail.feedback(false);
        }
        assert_eq!(rail.step(&inp).audit.arm.is_some(), risky);
        g.bench_function(name, |b| {
            b.iter(|| {
                let out = rail.step(black_box(&inp));
                rail.feedback(false);
                black_box(out)
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("stage");
    let inp = inputs(true);
    let model = dense_model();
    g.bench_function("cue_ood_72", |b| b.iter(|| black_box(&model).evaluate(black_box(&inp.cues.ranges))));
    let curv = CurvatureCue::default();
    g.bench_function("cue_curvature", |b| b.iter(|| curv.evaluate(black_box(0.01), black_box(0.12), black_box(12.0))));
    let ttc = TtcCue::default();
    g.bench_function("cue_ttc", |b| b.iter(|| ttc.evaluate(black_box(inp.cues.threat.as_ref()))));
    let w = [0.3f32, 0.4, 0.3];
    g.bench_function("irs_noisy_or", |b| b.iter(|| noisy_or(black_box(&w), black_box(&[0.2, 0.9, 0.4]))));
    let bcfg = BanditConfig::standard();
    let mut bandit = BanditState::new(&bcfg);
    let mut z = [0.0f32; 9];
    g.bench_function("bandit_select_9", |b| b.iter(|| bandit.select(black_box(&[0.2, 0.9, 0.4]), black_box(&mut z))));
    g.bench_function("bandit_update", |b| {
        b.iter(|| bandit.update(&bcfg, black_box(4), black_box(&[0.2, 0.9, 0.4]), black_box(1.0)))
    });
    let shields = StandardShields::default();
    let ctx = ShieldContext::from_inputs(&inp.cues, 70.0);
    g.bench_function("shield_all_3", |b| {
        b.iter(|| {
            let a = black_box(inp.action);
            (shields.apply(0, a, &ctx, 0.65), shields.apply(1, a, &ctx, 0.65), shields.apply(2, a, &ctx, 0.65))
        })
    });
    g.finish();

    println!("size_of::<Rail<72, 9>>() = {} bytes", core::mem::size_of::<Rail>());
    println!("size_of::<RailConfig<72, 9>>() = {} bytes", core::mem::size_of::<RailConfig>());
    println!("size_of::<RailState<9, 64>>() = {} bytes", core::mem::size_of::<rail_core::RailState>());
    println!("size_of::<AuditRecord<9>>() = {} bytes", core::mem::size_of::<rail_core::AuditRecord>());
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
