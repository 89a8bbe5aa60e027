//! Property tests: round trips and no-panic guarantees over arbitrary inputs.
#![allow(clippy::field_reassign_with_default, clippy::needless_range_loop)]

use proptest::prelude::*;
use rail_core::{Action, AuditRecord, Cue, Flags, OodModel};
use rail_std::audit::{read_log, AuditWriter, LogFormat, ReadMode};
use rail_std::model_file;
use rail_std::ood::OodCalibration;
use rail_std::replay::first_difference;
use rail_std::weights::{fit_weights, log_likelihood, IncidentSample, WeightFitOptions};

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![any::<u32>().prop_map(f32::from_bits), -2.0f32..2.0, Just(f32::NAN), Just(-0.0f32)]
}

fn any_action() -> impl Strategy<Value = Action> {
    (any_f32(), any_f32()).prop_map(|(s, a)| Action::new(s, a))
}

prop_compose! {
    fn any_record()(
        tick in any::<u32>(),
        cues in prop::array::uniform3(any_f32()),
        irs in any_f32(), irs_ema in any_f32(), alpha in any_f32(), arm_probability in any_f32(),
        dominant in 0usize..3,
        arm in prop::option::of(any::<u8>()),
        scores in prop::array::uniform9(any_f32()),
        action in any_action(), shield_action in any_action(), executed in any_action(),
        flags in 0u32..(1 << 12),
    ) -> AuditRecord<9> {
        AuditRecord {
            tick, cues, irs, irs_ema, alpha, arm, arm_probability, scores, action, shield_action, executed,
            dominant: Cue::from_index(dominant).unwrap(),
            flags: Flags::from_bits_retain(flags),
        }
    }
}

proptest! {
    #[test]
    fn any_records_round_trip_in_both_formats(recs in prop::collection::vec(any_record(), 0..8)) {
        for format in [LogFormat::JsonLines, LogFormat::Csv] {
            let mut w = AuditWriter::<_, 9>::new(Vec::new(), format).unwrap();
            recs.iter().for_each(|r| w.write(r).unwrap());
            let bytes = w.into_inner();
            let back = read_log::<_, 9>(&bytes[..], format, ReadMode::Strict).unwrap();
            prop_assert_eq!(back.records.len(), recs.len());
            for (a, b) in recs.iter().zip(&back.records) {
                prop_assert_eq!(first_difference(a, b), None);
            }
        }
    }

    #[test]
    fn reading_arbitrary_bytes_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = read_log::<_, 9>(&bytes[..], LogFormat::JsonLines, ReadMode::Strict);
        let _ = read_log::<_, 9>(&bytes[..], LogFormat::Csv, ReadMode::SkipMalformed);
        let _ = rail_std::replay::read_recording::<_, 4>(&bytes[..]);
        let _ = model_file::decode::<4>(&bytes);
    }

    #[test]
    fn parsing_arbitrary_config_text_never_panics(text in "[a-z_\\.\\[\\]= 0-9\"{},\n-]{0,160}") {
        let _ = rail_std::config::parse::<8>(&text, "x.toml".as_ref());
    }

    #[test]
    fn model_file_round_trips_any_valid_model(
        mean in prop::array::uniform4(0.0f32..1.0),
        low in prop::array::uniform6(-5.0f32..5.0),
        diag in prop::array::uniform4(0.01f32..50.0),
        mu_m in -10.0f32..10.0, delta_m in 1e-6f32..10.0,
    ) {
        let mut w = [[0.0f32; 4]; 4];
        let mut k = 0;
        for i in 0..4 {
            w[i][i] = diag[i];
            for j in 0..i {
                w[i][j] = low[k];
                k += 1;
            }
        }
        let m = OodModel::<4>::new(mean, w, mu_m, delta_m).unwrap();
        let bytes = model_file::encode(&m);
        prop_assert_eq!(model_file::decode::<4>(&bytes).unwrap(), m);
    }

    #[test]
    fn weight_fit_stays_on_the_simplex_and_never_loses_to_the_start(
        raw in prop::collection::vec((prop::array::uniform3(0.0f32..=1.0), any::<bool>()), 2..60)
    ) {
        let s: Vec<IncidentSample> = raw.iter().map(|(c, y)| IncidentSample { cues: *c, incident: *y }).collect();
        if let Ok(fit) = fit_weights(&s, &WeightFitOptions::default()) {
            prop_assert!(fit.weights.iter().all(|w| *w >= 0.0 && *w <= 1.0));
            prop_assert!((fit.weights.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            prop_assert!(fit.log_likelihood >= log_likelihood(&[1.0 / 3.0; 3], &s) - 1e-12);
        }
    }

    #[test]
    fn merging_shards_equals_one_pass(scans in prop::collection::vec(prop::array::uniform4(0.0f32..=1.0), 3..40), split in 0usize..40) {
        let split = split.min(scans.len());
        let mut all = OodCalibration::<4>::new();
        scans.iter().for_each(|s| all.update(s).unwrap());
        let (mut a, mut b) = (OodCalibration::<4>::new(), OodCalibration::<4>::new());
        scans[..split].iter().for_each(|s| a.update(s).unwrap());
        scans[split..].iter().for_each(|s| b.update(s).unwrap());
        a.merge(&b);
        let d = (a.covariance().unwrap() - all.covariance().unwrap()).abs().max();
        prop_assert!(d < 1e-12, "{}", d);
        for i in 0..4 {
            prop_assert!((a.mean()[i] - all.mean()[i]).abs() < 1e-12);
        }
    }
}

fn finite_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        any::<u32>().prop_map(f32::from_bits).prop_filter("finite", |x| x.is_finite()),
        Just(f32::from_bits(0x15ae_43fd)), // its shortest text double-rounds through f64
    ]
}

proptest! {
    #[test]
    fn config_text_round_trips_any_finite_value_bit_for_bit(v in prop::collection::vec(finite_f32(), 8), seed in 0u64..(1 << 62)) {
        use rail_std::config::{ConfigFile, OodSection};
        let mut f = ConfigFile::<72>::default();
        f.rail.weights[1] = v[0];
        f.rail.authority.full = v[1];
        f.rail.curvature.gain = v[2];
        f.rail.ttc.eps = v[3];
        f.rail.bandit.temperature = v[4];
        f.rail.bandit.theta0[2] = [v[5], v[6], v[7]];
        f.shields.speed_cap.k_p = v[7];
        f.rail.bandit.seed = seed;
        f.ood = OodSection { range_tolerance: Some(v[6]), ..OodSection::rail_default() };
        let text = f.to_toml().unwrap();
        let back: ConfigFile = toml::from_str(&text).unwrap();
        let bits = |c: &ConfigFile| {
            let r = &c.rail;
            let t = r.bandit.theta0[2];
            [r.weights[1], r.authority.full, r.curvature.gain, r.ttc.eps, r.bandit.temperature, t[0], t[1], t[2],
             c.shields.speed_cap.k_p, c.ood.range_tolerance.unwrap()].map(f32::to_bits)
        };
        prop_assert_eq!(bits(&back), bits(&f));
        prop_assert_eq!(back.rail.bandit.seed, seed);
        // and through JSON, as recordings store it
        let back: ConfigFile = serde_json::from_str(&serde_json::to_string(&f).unwrap()).unwrap();
        prop_assert_eq!(bits(&back), bits(&f));
    }
}
