//! IRS weight fitting recovers the weights synthetic incidents were drawn with.

use rail_core::{Action, AuditRecord, Cue, Flags};
use rail_std::weights::{fit_weights, log_likelihood, samples_from_log, IncidentSample, WeightFitOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn synthetic(w: [f64; 3], n: usize, seed: u64) -> Vec<IncidentSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let c: [f32; 3] = [rng.random(), rng.random(), rng.random()];
            let p = 1.0 - (0..3).map(|i| 1.0 - w[i] * f64::from(c[i])).product::<f64>();
            IncidentSample { cues: c, incident: rng.random::<f64>() < p }
        })
        .collect()
}

#[test]
fn recovers_known_weights() {
    for (w, seed) in [([0.2, 0.5, 0.3], 1), ([0.6, 0.1, 0.3], 2), ([0.0, 0.7, 0.3], 3)] {
        let s = synthetic(w, 40_000, seed);
        let fit = fit_weights(&s, &WeightFitOptions::default()).unwrap();
        let sum: f32 = fit.weights.iter().sum();
        assert!((sum - 1.0).abs() < 1e-6 && fit.weights.iter().all(|x| *x >= 0.0));
        for i in 0..3 {
            assert!((f64::from(fit.weights[i]) - w[i]).abs() < 0.04, "{w:?}: fitted {:?}", fit.weights);
        }
        assert!(fit.log_likelihood >= fit.log_likelihood_default - 1e-12);
    }
}

#[test]
fn no_point_of_a_fine_grid_does_better() {
    let s = synthetic([0.25, 0.45, 0.3], 3000, 7);
    let fit = fit_weights(&s, &WeightFitOptions::default()).unwrap();
    let mut best = f64::NEG_INFINITY;
    for a in 0..=100 {
        for b in 0..=(100 - a) {
            let w = [a as f64 / 100.0, b as f64 / 100.0, (100 - a - b) as f64 / 100.0];
            best = best.max(log_likelihood(&w, &s));
        }
    }
    assert!(fit.log_likelihood >= best - 1e-9, "fit {} vs grid {best}", fit.log_likelihood);
    // Deterministic: same data, same fit.
    assert_eq!(fit, fit_weights(&s, &WeightFitOptions::default()).unwrap());
}

fn rec(tick: u32, cues: [f32; 3], human: bool) -> AuditRecord<9> {
    AuditRecord {
        tick,
        cues,
        irs: 0.0,
        irs_ema: 0.0,
        dominant: Cue::Curvature,
        alpha: 0.0,
        arm: None,
        arm_probability: 0.0,
        scores: [0.0; 9],
        action: Action::ZERO,
        shield_action: Action::ZERO,
        executed: Action::ZERO,
        flags: if human { Flags::HUMAN_OVERRIDE } else { Flags::EMPTY },
    }
}

#[test]
fn samples_from_a_log_label_ticks_before_a_takeover() {
    // ticks 1..=10, takeover on 6 and 7 (one takeover), horizon 2
    let log: Vec<_> = (1..=10).map(|t| rec(t, [t as f32 / 10.0, 0.0, 0.0], t == 6 || t == 7)).collect();
    let s = samples_from_log(&log, 2);
    assert_eq!(s.len(), 8, "override ticks are not samples");
    let labels: Vec<(f32, bool)> = s.iter().map(|x| (x.cues[0], x.incident)).collect();
    assert_eq!(
        labels,
        vec![
            (0.1, false),
            (0.2, false),
            (0.3, false),
            (0.4, true),
            (0.5, true),
            (0.8, false),
            (0.9, false),
            (1.0, false)
        ]
    );
}
