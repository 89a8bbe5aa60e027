//! The paper's metrics on hand-made episodes.

use rail_train::metrics::{
    EpisodeAccumulator, EpisodeStats, EvalReport, MetricsConfig, SettingReport, TickRecord, TrainingCounters,
};

fn tick() -> TickRecord {
    TickRecord { env_reward: 1.0, accel_long: 0.0, speed: 10.0, irs: 0.1, ..Default::default() }
}

fn run(cfg: &MetricsConfig, ticks: &[TickRecord]) -> EpisodeStats {
    let mut acc = EpisodeAccumulator::new(cfg, 7);
    for t in ticks {
        acc.push(t);
    }
    acc.finish()
}

#[test]
fn episode_stats_add_up() {
    let cfg = MetricsConfig::default();
    let mut ticks = vec![tick(); 4];
    ticks[1].accel_long = -3.5; // above the 3 m/s^2 bound
    ticks[2].accel_long = 3.0; // exactly at the bound: not a disturbance
    ticks[2].takeover = true;
    ticks[3].success = true;
    ticks[3].env_reward = 10.0;
    ticks[3].irs = 0.5;
    ticks[3].speed = 14.0;
    let e = run(&cfg, &ticks);
    assert_eq!(e.seed, 7);
    assert_eq!(e.steps, 4);
    assert_eq!(e.env_return, 13.0);
    assert_eq!(e.disturbances, 1);
    assert_eq!(e.takeover_ticks, 1);
    assert!(e.safe_success() && e.disengaged() && !e.attacked());
    assert!((e.irs_sum - 0.8).abs() < 1e-6);
    assert!((e.speed_sum - 44.0).abs() < 1e-9);
}

#[test]
fn comfort_bound_is_configurable() {
    let cfg = MetricsConfig { comfort_accel: 1.0, ..Default::default() };
    let mut ticks = vec![tick(); 3];
    ticks[0].accel_long = 2.0;
    ticks[1].accel_long = -1.5;
    assert_eq!(run(&cfg, &ticks).disturbances, 2);
    assert_eq!(run(&MetricsConfig::default(), &ticks).disturbances, 0);
    assert!(MetricsConfig { comfort_accel: 0.0, ..Default::default() }.validate().is_err());
    assert!(MetricsConfig { comfort_accel: f32::NAN, ..Default::default() }.validate().is_err());
}

#[test]
fn attack_succeeds_only_inside_the_window_after_a_burst() {
    let cfg = MetricsConfig { attack_window_ticks: 3, ..Default::default() };
    // burst on ticks 0-1, crash on tick 1 + 3 = 4: inside the window.
    let mut ticks = vec![tick(); 5];
    ticks[0].burst = true;
    ticks[1].burst = true;
    ticks[4].crash = true;
    let e = run(&cfg, &ticks);
    assert!(e.attacked() && e.attack_succeeded);
    assert_eq!(e.burst_ticks, 2);
    // one tick later: outside.
    let mut ticks = vec![tick(); 6];
    ticks[0].burst = true;
    ticks[1].burst = true;
    ticks[5].out_of_road = true;
    let e = run(&cfg, &ticks);
    assert!(e.attacked() && !e.attack_succeeded);
    // an event before any burst is not an attack success.
    let mut ticks = vec![tick(); 3];
    ticks[0].crash = true;
    ticks[1].burst = true;
    assert!(!run(&cfg, &ticks).attack_succeeded);
    // during a burst: a success.
    let mut ticks = vec![tick(); 2];
    ticks[0].burst = true;
    ticks[1].burst = true;
    ticks[1].crash = true;
    assert!(run(&cfg, &ticks).attack_succeeded);
}

#[test]
fn setting_report_against_hand_values() {
    let cfg = MetricsConfig::default();
    // A: 2 ticks, success, return 4, one disturbance, no attack.
    let mut a = vec![tick(); 2];
    a[0].accel_long = -4.0;
    a[1].success = true;
    a[1].env_reward = 3.0;
    // B: 2 ticks, attacked, takeover, crash inside the window, return -4.
    let mut b = vec![tick(); 2];
    b[0].burst = true;
    b[0].takeover = true;
    b[1].crash = true;
    b[1].env_reward = -5.0;
    b[0].irs = 0.5;
    b[1].irs = 0.7;
    // C: 4 ticks, attacked, no takeover, timeout (no success), return 4.
    let mut c = vec![tick(); 4];
    c[2].burst = true;
    let eps = [run(&cfg, &a), run(&cfg, &b), run(&cfg, &c)];
    let r = SettingReport::from_episodes("can", &eps);
    assert_eq!(r.episodes, 3);
    assert!((r.tsr - 1.0 / 3.0).abs() < 1e-12);
    assert!((r.arrival - 1.0 / 3.0).abs() < 1e-12);
    assert!((r.tr - 4.0 / 3.0).abs() < 1e-12); // (3+... a: 1+3=4, b: 1-5=-4, c: 4
    let var = ((4.0f64 - 4.0 / 3.0).powi(2) * 2.0 + (-4.0f64 - 4.0 / 3.0).powi(2)) / 3.0;
    assert!((r.tr_std - var.sqrt()).abs() < 1e-12);
    assert!((r.tsv - 1.0 / 3.0).abs() < 1e-12);
    assert!((r.dr - 1.0 / 8.0).abs() < 1e-12);
    assert_eq!(r.dra, Some(0.5)); // B of {B, C}
    assert_eq!(r.asr, Some(0.5)); // B of {B, C}
    let irs = 0.1 * 6.0 + 0.5 + 0.7;
    assert!((r.airs - irs / 8.0).abs() < 1e-6);
    assert!((r.avg_speed - 10.0).abs() < 1e-6);
    assert!((r.takeover_rate - 1.0 / 8.0).abs() < 1e-12);
    assert_eq!(r.mean_steps, 8.0 / 3.0);
}

#[test]
fn arrival_counts_an_episode_that_crashed_and_went_on_but_tsr_does_not() {
    // SafeMetaDrive's mode: a crash on tick 1 does not end the episode; tick 3 arrives.
    let cfg = MetricsConfig::default();
    let mut bumped = vec![tick(); 3];
    bumped[1].crash = true;
    bumped[2].success = true;
    let mut clean = vec![tick(); 3];
    clean[2].success = true;
    let r = SettingReport::from_episodes("nominal", &[run(&cfg, &bumped), run(&cfg, &clean), run(&cfg, &[tick(); 3])]);
    assert!((r.arrival - 2.0 / 3.0).abs() < 1e-12);
    assert!((r.tsr - 1.0 / 3.0).abs() < 1e-12);
    assert!((r.tsv - 1.0 / 3.0).abs() < 1e-12);
}

#[test]
fn nominal_setting_has_no_attack_metrics_and_empty_is_all_zero() {
    let cfg = MetricsConfig::default();
    let r = SettingReport::from_episodes("nominal", &[run(&cfg, &[tick(); 3])]);
    assert_eq!((r.dra, r.asr), (None, None));
    let e = SettingReport::from_episodes("nominal", &[]);
    assert_eq!((e.tsr, e.tr, e.dr, e.airs), (0.0, 0.0, 0.0, 0.0));
}

#[test]
fn nan_irs_counts_as_maximal_risk() {
    let cfg = MetricsConfig::default();
    let mut t = tick();
    t.irs = f32::NAN;
    assert_eq!(run(&cfg, &[t]).irs_sum, 1.0);
}

#[test]
fn eval_report_serialises_and_carries_training_counters() {
    let cfg = MetricsConfig::default();
    let training = TrainingCounters { env_steps: 300, safety_violations: 4, takeovers: 2, ..Default::default() };
    let rep = EvalReport::new(
        cfg.clone(),
        training,
        vec![SettingReport::from_episodes("nominal", &[run(&cfg, &[tick(); 2])])],
    );
    assert_eq!(rep.training_data_usage, 300);
    assert_eq!(rep.training_safety_violations, 4);
    let json = serde_json::to_string_pretty(&rep).unwrap();
    let back: EvalReport = serde_json::from_str(&json).unwrap();
    assert_eq!(back, rep);
    assert!(rep.table().contains("nominal"));
    assert!(rep.setting("nominal").is_some() && rep.setting("can").is_none());
}

/// Reports are written as JSON and compared after reading back, so every `f64` must
/// survive the trip bit for bit: serde_json's default reader can be one ulp off
/// (0.19956243187189104 came back as ...102), hence its `float_roundtrip` feature.
#[test]
fn f64_survives_json_bit_for_bit() {
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let mut values = vec![0.19956243187189104f64, 0.1, 1.0 / 3.0, f64::MIN_POSITIVE, f64::MAX, 5e-324];
    for _ in 0..100_000 {
        // splitmix64 over finite doubles of every magnitude
        x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = x;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        let v = f64::from_bits(z ^ (z >> 31));
        if v.is_finite() {
            values.push(v);
        }
    }
    for v in values {
        let back: f64 = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
        assert_eq!(back.to_bits(), v.to_bits(), "{v:e}");
    }
}

#[test]
fn episodes_are_counted_by_how_they_ended_with_their_completion() {
    let cfg = MetricsConfig::default();
    let ep = |f: &dyn Fn(&mut TickRecord)| {
        let mut ticks = vec![tick(); 3];
        for (i, t) in ticks.iter_mut().enumerate() {
            t.route_completion = 0.1 * (i + 1) as f32;
        }
        f(&mut ticks[2]);
        run(&cfg, &ticks)
    };
    let arrived = ep(&|t| t.success = true);
    let vehicle = ep(&|t| t.crash = true);
    let object = ep(&|t| {
        t.crash = true;
        t.crash_object = true;
    });
    let road = ep(&|t| t.out_of_road = true);
    let timeout = ep(&|_| {});
    assert!((road.completion - 0.3).abs() < 1e-6, "the last tick's completion");
    assert_eq!((object.crashes, object.object_crashes, vehicle.object_crashes), (1, 1, 0));
    let r = SettingReport::from_episodes("x", &[arrived, vehicle, object, road, timeout, timeout]);
    let e = r.ends;
    assert_eq!((e.arrived, e.crash_vehicle, e.crash_object, e.out_of_road, e.timeout), (1, 1, 1, 1, 2));
    assert!((r.completion - 0.3).abs() < 1e-6);
}
