//! OOD calibration: fit rail-core's clean-LiDAR model from clean scans.
//!
//! 1. **Mean and covariance**, streamed in `f64` with Welford's update and Chan's merge
//!    ([`OodCalibration::update`], [`OodCalibration::merge`]), so a long recording never
//!    has to sit in memory and shards can be fitted in parallel. The result does not
//!    suffer the cancellation of the textbook `E[x x^T] - mu mu^T`.
//! 2. **Regularisation** `Sigma + eps I` (a beam that never changes, e.g. one that always
//!    reads full range, has zero variance), then **Cholesky** `Sigma + eps I = L L^T` and
//!    the **whitening factor** `W = L^-1` (lower triangular) that rail-core multiplies by
//!    at run time: `d(z) = |W (z - mu)|` is the Mahalanobis distance.
//! 3. **Threshold and scale** from the distances of *held-out* clean scans (scans the
//!    covariance was not fitted on, since in-sample distances are optimistically small).
//!    rail-core reads `r_ood = logistic((d - mu_m) / delta_m)`, and a tick counts as a
//!    detection when `r_ood > 0.5`, i.e. `d > mu_m`. So:
//!    - `mu_m` is the `(1 - target_fpr)` empirical quantile of the held-out distances:
//!      with `n` held-out scans and `m = floor(target_fpr * n)`, `mu_m` is the
//!      `(m + 1)`-th largest distance, so at most `m` held-out scans lie above it;
//!    - `delta_m = delta_scale * IQR / 1.349`, a robust estimate of the standard deviation
//!      of clean distances (the IQR of a normal is `1.349 sigma`), so with the default
//!      `delta_scale = 1` a scan one clean-sigma beyond the threshold reads `r = 0.73`
//!      and three sigmas beyond reads `r = 0.95`. It is floored at `1e-6 * max(mu_m, 1)`
//!      so degenerate data still gives a valid model.
//!
//! The distances used for the threshold are computed by rail-core's own `f32`
//! [`OodModel::distance`], so the false-positive rate reported is the one the
//! controller will show on those scans, rounding included.

use nalgebra::DMatrix;
use rail_core::{ConfigError, OodModel};

/// Why calibration failed.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// A scan had a non-finite range or one outside `[0, 1]`.
    #[error("{set} scan {index}: beam {beam} reads {value}, expected a finite range in [0, 1]")]
    BadScan {
        /// Which set (`"train"` or `"heldout"`).
        set: &'static str,
        /// Position of the scan in its set (0-based).
        index: usize,
        /// Offending beam.
        beam: usize,
        /// Its value.
        value: f32,
    },
    /// Too few scans to estimate what was asked.
    #[error("{set}: {found} scans, need at least {needed} ({why})")]
    TooFewScans {
        /// Which set.
        set: &'static str,
        /// How many there were.
        found: u64,
        /// How many are needed.
        needed: u64,
        /// What for.
        why: &'static str,
    },
    /// An option is out of range.
    #[error("calibration option `{option}` = {value}: {why}")]
    BadOption {
        /// The option.
        option: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        why: &'static str,
    },
    /// `Sigma + eps I` is not numerically positive definite.
    #[error("covariance + {eps:e} I is not positive definite: raise `eps`")]
    NotPositiveDefinite {
        /// The regularisation used.
        eps: f64,
    },
    /// rail-core rejected the fitted model.
    #[error("rail-core rejected the fitted model: {0}")]
    Model(#[from] ConfigError),
}

/// Options of [`OodCalibration::finish`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationOptions {
    /// Ridge `eps` added to the covariance diagonal (variance units: normalised range
    /// squared). Default `1e-4`, i.e. a beam with no variance is treated as having a
    /// standard deviation of 1 % of the maximum range.
    pub eps: f64,
    /// False-positive rate on held-out clean scans the threshold `mu_m` is set for, in
    /// `[0, 1)`. Default `0.01`.
    pub target_fpr: f64,
    /// `delta_m` in units of the clean distances' robust standard deviation. Default 1.
    pub delta_scale: f64,
    /// Range tolerance of the model (see `OodModel::with_range_tolerance`). Default `1e-3`.
    pub range_tolerance: f32,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self { eps: 1e-4, target_fpr: 0.01, delta_scale: 1.0, range_tolerance: 1e-3 }
    }
}

/// What a calibration produced and measured.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationReport {
    /// Scans the mean and covariance were fitted on.
    pub train_scans: u64,
    /// Held-out clean scans the threshold was set on.
    pub heldout_scans: usize,
    /// Options used.
    pub options: CalibrationOptions,
    /// Fitted centre `mu_m`.
    pub mu_m: f32,
    /// Fitted scale `delta_m`.
    pub delta_m: f32,
    /// Fraction of held-out clean scans the model flags (`d > mu_m`): the measured
    /// false-positive rate, at most `target_fpr`.
    pub fpr_heldout: f64,
    /// Median, 90 % quantile and maximum of the held-out distances.
    pub heldout_distance: [f32; 3],
    /// Smallest and largest eigenvalue of `Sigma + eps I`.
    pub eigen_range: [f64; 2],
    /// Detection rate on shifted scans, once measured with
    /// [`CalibrationReport::measure_shifted`].
    pub detection_rate_shifted: Option<f64>,
}

impl CalibrationReport {
    /// Fraction of `scans` the model flags as out of distribution (`r_ood > 0.5`, i.e.
    /// `d > mu_m`, or a range outside `[0, 1]`, which rail-core reads as maximal risk).
    /// On clean scans this is the false-positive rate, on shifted scans the detection
    /// rate. An empty set gives 0.
    pub fn detection_rate<const N: usize>(model: &OodModel<N>, scans: &[[f32; N]]) -> f64 {
        if scans.is_empty() {
            return 0.0;
        }
        let hits = scans.iter().filter(|s| model.evaluate(s).risk > 0.5).count();
        hits as f64 / scans.len() as f64
    }

    /// Measure the detection rate on `shifted` scans and keep it in the report.
    pub fn measure_shifted<const N: usize>(&mut self, model: &OodModel<N>, shifted: &[[f32; N]]) -> f64 {
        let r = Self::detection_rate(model, shifted);
        self.detection_rate_shifted = Some(r);
        r
    }
}

impl std::fmt::Display for CalibrationReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "OOD calibration")?;
        writeln!(f, "  train scans        {}", self.train_scans)?;
        writeln!(f, "  held-out scans     {}", self.heldout_scans)?;
        writeln!(f, "  eps                {:e}", self.options.eps)?;
        writeln!(f, "  eigenvalues        [{:.3e}, {:.3e}]", self.eigen_range[0], self.eigen_range[1])?;
        writeln!(f, "  mu_m / delta_m     {:.4} / {:.4}", self.mu_m, self.delta_m)?;
        let [p50, p90, max] = self.heldout_distance;
        writeln!(f, "  held-out distance  median {p50:.3}, p90 {p90:.3}, max {max:.3}")?;
        writeln!(f, "  FPR held-out       {:.4} (target {:.4})", self.fpr_heldout, self.options.target_fpr)?;
        match self.detection_rate_shifted {
            Some(d) => writeln!(f, "  detection shifted  {d:.4}"),
            None => writeln!(f, "  detection shifted  (not measured)"),
        }
    }
}

/// A whitening factor `W = L^-1` as rail-core's `f32` rows (boxed: 20 KiB for 72 beams).
pub type Whitening<const N: usize> = Box<[[f32; N]; N]>;

/// Streaming estimator of the clean-scan mean and covariance of an `N`-beam LiDAR, and
/// the fit of the whole [`OodModel`].
///
/// ```
/// use rail_std::ood::{CalibrationOptions, CalibrationReport, OodCalibration};
/// use rail_std::synth::SyntheticLidar;
///
/// let mut lidar = SyntheticLidar::<16>::new(7);
/// let train: Vec<[f32; 16]> = (0..2000).map(|_| lidar.scan()).collect();
/// let heldout: Vec<[f32; 16]> = (0..1000).map(|_| lidar.scan()).collect();
/// let opts = CalibrationOptions { target_fpr: 0.05, ..Default::default() };
/// let (model, report) = OodCalibration::fit(&train, &heldout, &opts).unwrap();
/// assert!(report.fpr_heldout <= 0.05);
/// let spoofed: Vec<[f32; 16]> = heldout.iter().map(|s| SyntheticLidar::spoof_sector(s, 0, 4, 0.05)).collect();
/// assert!(CalibrationReport::detection_rate(&model, &spoofed) > 0.95);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct OodCalibration<const N: usize = 72> {
    count: u64,
    mean: Vec<f64>,
    /// Lower triangle (row-major, `i >= j`) of the sum of squared deviations `M2`.
    m2: Vec<f64>,
}

impl<const N: usize> Default for OodCalibration<N> {
    fn default() -> Self {
        Self::new()
    }
}

#[inline]
fn tri(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

fn check_scan<const N: usize>(set: &'static str, index: usize, scan: &[f32; N]) -> Result<(), CalibrationError> {
    match scan.iter().position(|z| !(*z >= 0.0 && *z <= 1.0)) {
        Some(beam) => Err(CalibrationError::BadScan { set, index, beam, value: scan[beam] }),
        None => Ok(()),
    }
}

impl<const N: usize> OodCalibration<N> {
    /// An empty estimator.
    pub fn new() -> Self {
        Self { count: 0, mean: vec![0.0; N], m2: vec![0.0; N * (N + 1) / 2] }
    }

    /// Scans seen so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Add one clean scan (ranges normalised to `[0, 1]`).
    ///
    /// Welford: `delta = z - mean_old`, `mean += delta / n`, `M2 += delta (z - mean_new)^T`.
    pub fn update(&mut self, scan: &[f32; N]) -> Result<(), CalibrationError> {
        check_scan("train", self.count as usize, scan)?;
        self.count += 1;
        let n = self.count as f64;
        let mut d_old = [0.0f64; N];
        let mut d_new = [0.0f64; N];
        for (((z, m), o), w) in scan.iter().zip(&mut self.mean).zip(&mut d_old).zip(&mut d_new) {
            let z = f64::from(*z);
            *o = z - *m;
            *m += *o / n;
            *w = z - *m;
        }
        for (i, a) in d_old.iter().enumerate() {
            let row = &mut self.m2[tri(i, 0)..=tri(i, i)];
            for (m, b) in row.iter_mut().zip(&d_new) {
                *m += a * b;
            }
        }
        Ok(())
    }

    /// Fold in an estimator fitted on another shard (Chan et al.):
    /// `M2 = M2_a + M2_b + delta delta^T n_a n_b / n` with `delta = mean_b - mean_a`.
    /// The result equals fitting on both shards at once, up to rounding.
    pub fn merge(&mut self, other: &Self) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = other.clone();
            return;
        }
        let (na, nb) = (self.count as f64, other.count as f64);
        let n = na + nb;
        let delta: Vec<f64> = (0..N).map(|i| other.mean[i] - self.mean[i]).collect();
        let f = na * nb / n;
        for i in 0..N {
            for j in 0..=i {
                self.m2[tri(i, j)] += other.m2[tri(i, j)] + delta[i] * delta[j] * f;
            }
            self.mean[i] += delta[i] * nb / n;
        }
        self.count += other.count;
    }

    /// Clean-scan mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Unbiased sample covariance (`M2 / (n - 1)`), `N x N`.
    pub fn covariance(&self) -> Result<DMatrix<f64>, CalibrationError> {
        if self.count < 2 {
            return Err(CalibrationError::TooFewScans {
                set: "train",
                found: self.count,
                needed: 2,
                why: "a covariance",
            });
        }
        let s = 1.0 / (self.count - 1) as f64;
        Ok(DMatrix::from_fn(N, N, |i, j| {
            let (a, b) = if i >= j { (i, j) } else { (j, i) };
            self.m2[tri(a, b)] * s
        }))
    }

    /// `W = L^-1` with `Sigma + eps I = L L^T`, as rail-core's `f32` rows, and the
    /// extreme eigenvalues of `Sigma + eps I`.
    pub fn whitening(&self, eps: f64) -> Result<(Whitening<N>, [f64; 2]), CalibrationError> {
        if !(eps.is_finite() && eps >= 0.0) {
            return Err(CalibrationError::BadOption { option: "eps", value: eps, why: "must be finite and >= 0" });
        }
        let mut s = self.covariance()?;
        for i in 0..N {
            s[(i, i)] += eps;
        }
        let eig = s.clone().symmetric_eigenvalues();
        let eigen_range = [eig.min(), eig.max()];
        let chol = s.cholesky().ok_or(CalibrationError::NotPositiveDefinite { eps })?;
        let l = chol.l();
        let w =
            l.solve_lower_triangular(&DMatrix::identity(N, N)).ok_or(CalibrationError::NotPositiveDefinite { eps })?;
        let mut rows = Box::new([[0.0f32; N]; N]);
        for (i, row) in rows.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate().take(i + 1) {
                *x = w[(i, j)] as f32;
            }
        }
        if !rows.iter().enumerate().all(|(i, r)| r[i] > 0.0 && r.iter().all(|x| x.is_finite())) {
            return Err(CalibrationError::NotPositiveDefinite { eps });
        }
        Ok((rows, eigen_range))
    }

    /// Finish the fit: whitening from the scans seen so far, threshold and scale from
    /// `heldout` clean scans (see the module docs).
    pub fn finish(
        &self,
        heldout: &[[f32; N]],
        opts: &CalibrationOptions,
    ) -> Result<(OodModel<N>, CalibrationReport), CalibrationError> {
        if !(opts.target_fpr >= 0.0 && opts.target_fpr < 1.0) {
            return Err(CalibrationError::BadOption {
                option: "target_fpr",
                value: opts.target_fpr,
                why: "must lie in [0, 1)",
            });
        }
        if !(opts.delta_scale.is_finite() && opts.delta_scale > 0.0) {
            return Err(CalibrationError::BadOption {
                option: "delta_scale",
                value: opts.delta_scale,
                why: "must be finite and > 0",
            });
        }
        if heldout.len() < 4 {
            return Err(CalibrationError::TooFewScans {
                set: "heldout",
                found: heldout.len() as u64,
                needed: 4,
                why: "a quantile threshold and an IQR",
            });
        }
        for (i, s) in heldout.iter().enumerate() {
            check_scan("heldout", i, s)?;
        }
        let (w, eigen_range) = self.whitening(opts.eps)?;
        let mean: [f32; N] = core::array::from_fn(|i| self.mean[i] as f32);
        // Provisional centre and scale: only the whitening matters for the distances.
        let probe = OodModel::new(mean, *w, 1.0, 1.0)?.with_range_tolerance(opts.range_tolerance)?;
        let mut d: Vec<f32> = heldout.iter().filter_map(|s| probe.distance(s)).collect();
        d.sort_by(f32::total_cmp);
        let n = d.len();
        let m = ((opts.target_fpr * n as f64).floor() as usize).min(n - 1);
        let mu_m = d[n - 1 - m];
        let q = |p: f64| d[((p * (n - 1) as f64).round() as usize).min(n - 1)];
        let iqr = f64::from(q(0.75) - q(0.25));
        let floor = 1e-6 * f64::from(mu_m).max(1.0);
        let delta_m = (opts.delta_scale * iqr / 1.349).max(floor) as f32;
        let model = OodModel::new(mean, *w, mu_m, delta_m)?.with_range_tolerance(opts.range_tolerance)?;
        let mut report = CalibrationReport {
            train_scans: self.count,
            heldout_scans: n,
            options: *opts,
            mu_m,
            delta_m,
            fpr_heldout: 0.0,
            heldout_distance: [q(0.5), q(0.9), d[n - 1]],
            eigen_range,
            detection_rate_shifted: None,
        };
        report.fpr_heldout = CalibrationReport::detection_rate(&model, heldout);
        Ok((model, report))
    }

    /// Fit on `train` scans, set the threshold on `heldout` scans.
    pub fn fit(
        train: &[[f32; N]],
        heldout: &[[f32; N]],
        opts: &CalibrationOptions,
    ) -> Result<(OodModel<N>, CalibrationReport), CalibrationError> {
        let mut c = Self::new();
        for s in train {
            c.update(s)?;
        }
        c.finish(heldout, opts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SyntheticLidar;

    #[test]
    fn welford_matches_two_pass_and_merge_matches_one_pass() {
        let mut lidar = SyntheticLidar::<6>::new(3);
        let scans: Vec<[f32; 6]> = (0..500).map(|_| lidar.scan()).collect();
        let mut all = OodCalibration::<6>::new();
        scans.iter().for_each(|s| all.update(s).unwrap());
        // two-pass oracle
        let n = scans.len() as f64;
        let mean: Vec<f64> = (0..6).map(|i| scans.iter().map(|s| f64::from(s[i])).sum::<f64>() / n).collect();
        let cov = all.covariance().unwrap();
        for i in 0..6 {
            assert!((all.mean()[i] - mean[i]).abs() < 1e-12);
            for j in 0..6 {
                let c: f64 =
                    scans.iter().map(|s| (f64::from(s[i]) - mean[i]) * (f64::from(s[j]) - mean[j])).sum::<f64>()
                        / (n - 1.0);
                assert!((cov[(i, j)] - c).abs() < 1e-12, "{i},{j}");
            }
        }
        let (mut a, mut b) = (OodCalibration::<6>::new(), OodCalibration::<6>::new());
        scans[..123].iter().for_each(|s| a.update(s).unwrap());
        scans[123..].iter().for_each(|s| b.update(s).unwrap());
        a.merge(&b);
        assert_eq!(a.count(), 500);
        let c2 = a.covariance().unwrap();
        assert!((c2 - cov).abs().max() < 1e-12);
    }

    #[test]
    fn rejects_bad_input() {
        let mut c = OodCalibration::<2>::new();
        let e = c.update(&[0.5, f32::NAN]).unwrap_err();
        assert!(matches!(e, CalibrationError::BadScan { beam: 1, index: 0, .. }), "{e}");
        assert!(matches!(c.covariance(), Err(CalibrationError::TooFewScans { .. })));
        c.update(&[0.5, 0.5]).unwrap();
        c.update(&[0.5, 0.5]).unwrap();
        // constant beams: singular without eps, fine with it
        assert!(matches!(c.whitening(0.0), Err(CalibrationError::NotPositiveDefinite { .. })));
        assert!(c.whitening(1e-4).is_ok());
        let opts = CalibrationOptions { target_fpr: 1.5, ..Default::default() };
        assert!(matches!(
            c.finish(&[[0.5; 2]; 8], &opts),
            Err(CalibrationError::BadOption { option: "target_fpr", .. })
        ));
    }
}
