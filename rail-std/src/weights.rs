//! IRS weight fitting: the Noisy-OR weights that best predict logged incidents.
//!
//! Model: an incident follows a tick with probability `p(c) = 1 - prod_i (1 - w_i c_i)`,
//! exactly the IRS rail-core computes. Given logged pairs (cue vector `c`, incident
//! within the horizon `y`), [`fit_weights`] maximises the Bernoulli log-likelihood
//! `sum y ln p + (1 - y) ln (1 - p)` over the simplex `w_i >= 0, sum w_i = 1` by projected
//! gradient ascent with a backtracking step (deterministic: no sampling, fixed start at
//! the centre of the simplex). The paper's `(0.3, 0.4, 0.3)` stay rail-core's default;
//! fitting is opt-in.

use rail_core::{AuditRecord, Flags};

/// One logged example.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IncidentSample {
    /// Cue vector `[r_curv, r_ttc, r_ood]`, each in `[0, 1]`.
    pub cues: [f32; 3],
    /// An incident (e.g. a takeover or a collision) followed within the horizon.
    pub incident: bool,
}

/// Why the fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightFitError {
    /// No samples.
    #[error("no samples to fit IRS weights on")]
    Empty,
    /// A sample's cue is not in `[0, 1]`.
    #[error("sample {index}: cue {cue} = {value} is not in [0, 1]")]
    BadCue {
        /// Sample position.
        index: usize,
        /// Cue position (0 curvature, 1 TTC, 2 OOD).
        cue: usize,
        /// Its value.
        value: f32,
    },
    /// Every sample had the same outcome: the likelihood has no interior maximum.
    #[error("all {n} samples are {}: the weights are not identifiable", if *incidents { "incidents" } else { "non-incidents" })]
    OneClass {
        /// Number of samples.
        n: usize,
        /// Which outcome they all have.
        incidents: bool,
    },
}

/// Options of [`fit_weights`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WeightFitOptions {
    /// Iteration cap. Default 500.
    pub max_iterations: usize,
    /// Stop when an iteration improves the mean log-likelihood by less than this. Default `1e-12`.
    pub tolerance: f64,
}

impl Default for WeightFitOptions {
    fn default() -> Self {
        Self { max_iterations: 500, tolerance: 1e-12 }
    }
}

/// A fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WeightFit {
    /// The weights, on the simplex, ready for `RailConfig::weights`.
    pub weights: [f32; 3],
    /// Mean log-likelihood per sample at the fit.
    pub log_likelihood: f64,
    /// Mean log-likelihood of the paper's default weights, for comparison.
    pub log_likelihood_default: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Samples and incidents among them.
    pub samples: usize,
    /// Incidents among the samples.
    pub incidents: usize,
}

const P_MIN: f64 = 1e-12;

/// Mean log-likelihood of `samples` under weights `w`.
pub fn log_likelihood(w: &[f64; 3], samples: &[IncidentSample]) -> f64 {
    if samples.is_empty() {
        return 0.0;
    }
    let s: f64 = samples
        .iter()
        .map(|s| {
            let keep: f64 = (0..3).map(|i| 1.0 - w[i] * f64::from(s.cues[i])).product();
            let p = (1.0 - keep).clamp(P_MIN, 1.0 - P_MIN);
            if s.incident {
                p.ln()
            } else {
                (1.0 - p).ln()
            }
        })
        .sum();
    s / samples.len() as f64
}

fn gradient(w: &[f64; 3], samples: &[IncidentSample]) -> [f64; 3] {
    let mut g = [0.0; 3];
    for s in samples {
        let c = s.cues.map(f64::from);
        let f = [1.0 - w[0] * c[0], 1.0 - w[1] * c[1], 1.0 - w[2] * c[2]];
        let keep = f[0] * f[1] * f[2];
        let p = (1.0 - keep).clamp(P_MIN, 1.0 - P_MIN);
        for i in 0..3 {
            // d keep / d w_i = -c_i prod_{j != i} f_j
            let others: f64 = (0..3).filter(|j| *j != i).map(|j| f[j]).product();
            let dp = c[i] * others;
            g[i] += if s.incident { dp / p } else { -dp / (1.0 - p) };
        }
    }
    let n = samples.len() as f64;
    g.map(|x| x / n)
}

/// Euclidean projection onto the probability simplex (sort-based, Held et al.).
pub fn project_to_simplex(v: [f64; 3]) -> [f64; 3] {
    let mut u = v;
    u.sort_by(|a, b| b.total_cmp(a));
    let mut css = 0.0;
    let mut theta = 0.0;
    for (k, uk) in u.iter().enumerate() {
        css += uk;
        let t = (css - 1.0) / (k + 1) as f64;
        if uk - t > 0.0 {
            theta = t;
        }
    }
    v.map(|x| (x - theta).max(0.0))
}

/// Fit the IRS weights to `samples`.
///
/// ```
/// use rail_std::weights::{fit_weights, IncidentSample, WeightFitOptions};
/// // TTC risk alone explains every incident here.
/// let samples: Vec<IncidentSample> = (0..200)
///     .map(|i| IncidentSample { cues: [0.5, (i % 2) as f32, 0.5], incident: i % 2 == 1 })
///     .collect();
/// let fit = fit_weights(&samples, &WeightFitOptions::default()).unwrap();
/// assert!(fit.weights[1] > 0.99);
/// assert!((fit.weights.iter().sum::<f32>() - 1.0).abs() < 1e-6);
/// ```
pub fn fit_weights(samples: &[IncidentSample], opts: &WeightFitOptions) -> Result<WeightFit, WeightFitError> {
    if samples.is_empty() {
        return Err(WeightFitError::Empty);
    }
    for (index, s) in samples.iter().enumerate() {
        if let Some(cue) = s.cues.iter().position(|c| !(*c >= 0.0 && *c <= 1.0)) {
            return Err(WeightFitError::BadCue { index, cue, value: s.cues[cue] });
        }
    }
    let incidents = samples.iter().filter(|s| s.incident).count();
    if incidents == 0 || incidents == samples.len() {
        return Err(WeightFitError::OneClass { n: samples.len(), incidents: incidents > 0 });
    }
    let mut w = [1.0 / 3.0; 3];
    let mut ll = log_likelihood(&w, samples);
    let mut step = 1.0;
    let mut iterations = 0;
    while iterations < opts.max_iterations {
        iterations += 1;
        let g = gradient(&w, samples);
        let mut improved = false;
        // Backtracking: halve the step until the projected move improves the fit.
        for _ in 0..60 {
            let cand = project_to_simplex([w[0] + step * g[0], w[1] + step * g[1], w[2] + step * g[2]]);
            let l = log_likelihood(&cand, samples);
            if l > ll {
                let gain = l - ll;
                w = cand;
                ll = l;
                improved = gain >= opts.tolerance;
                step *= 1.5;
                break;
            }
            step *= 0.5;
        }
        if !improved {
            break;
        }
    }
    Ok(WeightFit {
        weights: to_f32_simplex(w),
        log_likelihood: ll,
        log_likelihood_default: log_likelihood(&[0.3, 0.4, 0.3], samples),
        iterations,
        samples: samples.len(),
        incidents,
    })
}

/// `f32` weights that sum to 1 as closely as `f32` allows (the largest absorbs the rounding).
fn to_f32_simplex(w: [f64; 3]) -> [f32; 3] {
    let mut out = w.map(|x| x as f32);
    let big = (0..3).max_by(|a, b| w[*a].total_cmp(&w[*b])).unwrap_or(0);
    let rest: f32 = (0..3).filter(|i| *i != big).map(|i| out[i]).sum();
    out[big] = (1.0 - rest).max(0.0);
    out
}

/// Incident samples from an audit log: the cue vector of every tick, labelled an
/// incident when a human override (takeover) starts within the next `horizon` ticks
/// (the tick itself excluded: a takeover's own tick is already human-driven).
/// Records are taken in log order.
pub fn samples_from_log<const K: usize>(records: &[AuditRecord<K>], horizon: usize) -> Vec<IncidentSample> {
    let starts: Vec<bool> = records
        .iter()
        .enumerate()
        .map(|(i, r)| r.flags.contains(Flags::HUMAN_OVERRIDE) && (i == 0 || !records[i - 1].human_override()))
        .collect();
    // next_start[i]: index of the first takeover start strictly after i.
    let mut next = vec![usize::MAX; records.len()];
    let mut upcoming = usize::MAX;
    for i in (0..records.len()).rev() {
        next[i] = upcoming;
        if starts[i] {
            upcoming = i;
        }
    }
    records
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.human_override())
        .map(|(i, r)| IncidentSample { cues: r.cues, incident: next[i] != usize::MAX && next[i] - i <= horizon })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_hand_computed() {
        assert_eq!(project_to_simplex([0.2, 0.3, 0.5]), [0.2, 0.3, 0.5]);
        let p = project_to_simplex([1.0, 1.0, -1.0]);
        assert!((p[0] - 0.5).abs() < 1e-12 && (p[1] - 0.5).abs() < 1e-12 && p[2] == 0.0);
        assert_eq!(project_to_simplex([5.0, 0.0, 0.0]), [1.0, 0.0, 0.0]);
    }

    #[test]
    fn rejects_degenerate_samples() {
        let o = WeightFitOptions::default();
        assert_eq!(fit_weights(&[], &o), Err(WeightFitError::Empty));
        let s = [IncidentSample { cues: [0.1, 0.2, 0.3], incident: true }];
        assert!(matches!(fit_weights(&s, &o), Err(WeightFitError::OneClass { incidents: true, .. })));
        let s = [IncidentSample { cues: [0.1, 1.2, 0.3], incident: true }];
        assert_eq!(fit_weights(&s, &o), Err(WeightFitError::BadCue { index: 0, cue: 1, value: 1.2 }));
    }
}
