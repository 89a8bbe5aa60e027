//! LiDAR observation-shift cue: is this scan plausible under the clean-sensor model?
//!
//! `r_ood = logistic((sqrt((z-mu)^T (Sigma + eps I)^-1 (z-mu)) - mu_m) / delta_m)`.
//!
//! The inverse is never formed at run time. Calibration (rail-std) factors
//! `Sigma + eps I = L L^T` (Cholesky) and stores the lower-triangular whitening factor
//! `W = L^-1`; then `(z-mu)^T (Sigma + eps I)^-1 (z-mu) = |W (z-mu)|^2`, one triangular
//! matrix-vector product of `N (N + 1) / 2` multiply-adds (2,628 for 72 beams).

use super::CueReading;
use crate::config::{ConfigError, ConfigErrorKind};
use crate::math::{dot, logistic};

/// Column storage with register tiling everywhere except soft-float Arm (Cortex-M3),
/// where every multiply-add is a library call and the row form does the fewest.
/// Measured under QEMU on the M4F: tiled columns of 8 take 7,280 instructions for the
/// 72-beam product, serial rows 12,920 (BENCHMARKS.md).
const DEFAULT_BY_COLUMNS: bool = !cfg!(all(target_arch = "arm", not(target_abi = "eabihf")));

/// Outputs per register tile: 16 fill four SSE or one AVX-512 register on a host; the
/// M4F has 32 single-precision registers, and 16 accumulators spill.
const TILE: usize = if cfg!(target_arch = "arm") { 8 } else { 16 };

/// `y = W e` for column storage (`factor[j][i] = W[i][j]`), `T` outputs at a time: a tile
/// of accumulators stays in registers while the columns up to the tile's last row
/// stream past. Within a tile each `y_i` sums `j = 0, 1, ...` in order from `0.0`, the
/// same order as the row form; zeros above the diagonal inside a tile add exact zeros.
#[inline]
fn tiled_product<const N: usize, const T: usize>(factor: &[[f32; N]; N], e: &[f32; N], y: &mut [f32; N]) {
    let (tiles, tail) = y.as_chunks_mut::<T>();
    let mut i0 = 0usize;
    for tile in tiles.iter_mut() {
        let mut acc = [0.0f32; T];
        for (col, ej) in factor.iter().zip(e).take(i0 + T) {
            if let Some(w) = col.get(i0..).and_then(|c| c.first_chunk::<T>()) {
                for (a, wij) in acc.iter_mut().zip(w) {
                    *a += wij * ej;
                }
            }
        }
        *tile = acc;
        i0 += T;
    }
    for (col, ej) in factor.iter().zip(e) {
        if let Some(w) = col.get(i0..) {
            for (yi, wij) in tail.iter_mut().zip(w) {
                *yi += wij * ej;
            }
        }
    }
}

/// The clean-scan model of an `N`-beam LiDAR: mean, whitening factor and the centre and
/// scale of the Mahalanobis distance.
///
/// The factor is given row by row (row `i` of the lower-triangular `W = L^-1`; entries
/// above the diagonal are ignored). Every `y_i = sum_j W_ij e_j` is summed in the same
/// order, `j` ascending from `0.0`, on every target, so the host and the MCU agree bit
/// for bit; only the memory layout differs:
/// - normally the factor is stored by columns and the product runs tile by tile: 16
///   (host) or 8 (Cortex-M4F) outputs stay in registers while the columns up to the
///   tile's last row stream past;
/// - on soft-float Arm (Cortex-M3) it is stored by rows and each `y_i` is one sequential
///   dot product over the `i + 1` non-zero entries, the fewest library calls.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OodModel<const N: usize = 72> {
    mean: [f32; N],
    /// `factor[j][i] = W[i][j]` when `by_columns`, else `factor[i][j] = W[i][j]`; zero
    /// above the diagonal either way.
    factor: [[f32; N]; N],
    by_columns: bool,
    mu_m: f32,
    delta_m: f32,
    range_tolerance: f32,
}

impl<const N: usize> OodModel<N> {
    /// A model from calibrated parts.
    ///
    /// Rejects non-finite entries, a non-positive diagonal (a whitening factor
    /// `L^-1` of a positive-definite matrix has a positive diagonal), and `delta_m <= 0`.
    /// Entries above the diagonal are set to zero.
    pub fn new(mean: [f32; N], mut whitening: [[f32; N]; N], mu_m: f32, delta_m: f32) -> Result<Self, ConfigError> {
        if N == 0 {
            return Err(ConfigError::new("ood.beams", ConfigErrorKind::Inconsistent));
        }
        if !mean.iter().all(|m| m.is_finite()) {
            return Err(ConfigError::new("ood.mean", ConfigErrorKind::NonFinite));
        }
        for (i, row) in whitening.iter_mut().enumerate() {
            for (j, w) in row.iter_mut().enumerate() {
                if j > i {
                    *w = 0.0;
                } else if !w.is_finite() {
                    return Err(ConfigError::new("ood.whitening", ConfigErrorKind::NonFinite));
                } else if j == i && *w <= 0.0 {
                    return Err(ConfigError::new("ood.whitening", ConfigErrorKind::NotPositive));
                }
            }
        }
        if !mu_m.is_finite() {
            return Err(ConfigError::new("ood.mu_m", ConfigErrorKind::NonFinite));
        }
        if !delta_m.is_finite() {
            return Err(ConfigError::new("ood.delta_m", ConfigErrorKind::NonFinite));
        }
        if delta_m <= 0.0 {
            return Err(ConfigError::new("ood.delta_m", ConfigErrorKind::NotPositive));
        }
        let mut m = Self { mean, factor: whitening, by_columns: false, mu_m, delta_m, range_tolerance: 1e-3 };
        if DEFAULT_BY_COLUMNS {
            m.transpose_storage();
        }
        Ok(m)
    }

    /// Switch between row and column storage (same values, same results).
    fn transpose_storage(&mut self) {
        for i in 0..N {
            for j in 0..i {
                let (a, b) = (self.entry(i, j), self.entry(j, i));
                self.set_entry(i, j, b);
                self.set_entry(j, i, a);
            }
        }
        self.by_columns = !self.by_columns;
    }

    fn entry(&self, r: usize, c: usize) -> f32 {
        self.factor.get(r).and_then(|x| x.get(c)).copied().unwrap_or(0.0)
    }

    fn set_entry(&mut self, r: usize, c: usize, v: f32) {
        if let Some(x) = self.factor.get_mut(r).and_then(|x| x.get_mut(c)) {
            *x = v;
        }
    }

    /// The same model with the other memory layout (row storage where columns are the
    /// default and vice versa), to check that both layouts give bit-identical distances.
    #[doc(hidden)]
    pub fn with_other_layout(mut self) -> Self {
        self.transpose_storage();
        self
    }

    /// An uncalibrated placeholder: every beam independent with mean `mean` and standard
    /// deviation `std`, centre `sqrt(N)` (the expected distance of an in-distribution
    /// scan) and scale `sqrt(N) / 4`.
    ///
    /// Only for bring-up and tests: calibrate a real model from clean scans with
    /// rail-std before trusting the OOD cue.
    pub fn isotropic(mean: f32, std: f32) -> Result<Self, ConfigError> {
        if !(std > 0.0 && std.is_finite()) {
            return Err(ConfigError::new("ood.std", ConfigErrorKind::NotPositive));
        }
        if !mean.is_finite() {
            return Err(ConfigError::new("ood.mean", ConfigErrorKind::NonFinite));
        }
        if N == 0 {
            return Err(ConfigError::new("ood.beams", ConfigErrorKind::Inconsistent));
        }
        Ok(Self::isotropic_unchecked(mean, std))
    }

    /// [`OodModel::isotropic`] for arguments the caller knows to be valid (finite mean,
    /// positive finite std, `N > 0`), so constant defaults need no panic path.
    pub(crate) fn isotropic_unchecked(mean: f32, std: f32) -> Self {
        let mut factor = [[0.0f32; N]; N];
        for (i, row) in factor.iter_mut().enumerate() {
            if let Some(d) = row.get_mut(i) {
                *d = 1.0 / std;
            }
        }
        let s = libm::sqrtf(N as f32);
        // Diagonal: the same in either layout.
        Self {
            mean: [mean; N],
            factor,
            by_columns: DEFAULT_BY_COLUMNS,
            mu_m: s,
            delta_m: 0.25 * s,
            range_tolerance: 1e-3,
        }
    }

    /// Accept ranges up to this far outside `[0, 1]` as rounding, not as a fault.
    pub fn with_range_tolerance(mut self, tol: f32) -> Result<Self, ConfigError> {
        if !(0.0..=0.5).contains(&tol) {
            return Err(ConfigError::new("ood.range_tolerance", ConfigErrorKind::OutOfRange));
        }
        self.range_tolerance = tol;
        Ok(self)
    }

    /// Clean-scan mean `mu`.
    pub fn mean(&self) -> &[f32; N] {
        &self.mean
    }

    /// Lower-triangular whitening factor `W = L^-1`, row by row (a copy, for saving and
    /// inspection; the hot loop uses the transposed storage).
    pub fn whitening(&self) -> [[f32; N]; N] {
        let mut w = [[0.0f32; N]; N];
        for (i, row) in w.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = self.whitening_at(i, j);
            }
        }
        w
    }

    /// Entry `W[i][j]` of the whitening factor (0 above the diagonal or out of range).
    pub fn whitening_at(&self, i: usize, j: usize) -> f32 {
        if self.by_columns {
            self.entry(j, i)
        } else {
            self.entry(i, j)
        }
    }

    /// Centre `mu_m` of the Mahalanobis distance.
    pub fn mu_m(&self) -> f32 {
        self.mu_m
    }

    /// Scale `delta_m` of the Mahalanobis distance.
    pub fn delta_m(&self) -> f32 {
        self.delta_m
    }

    /// Tolerance around `[0, 1]` for a range reading.
    pub fn range_tolerance(&self) -> f32 {
        self.range_tolerance
    }

    /// Mahalanobis distance `|W (z - mu)|` of a scan, or `None` if any range is
    /// non-finite or outside `[0, 1]` (beyond the tolerance).
    #[inline]
    pub fn distance(&self, ranges: &[f32; N]) -> Option<f32> {
        let lo = -self.range_tolerance;
        let hi = 1.0 + self.range_tolerance;
        let mut e = [0.0f32; N];
        let mut bad = false;
        for ((e, z), m) in e.iter_mut().zip(ranges).zip(&self.mean) {
            // `!(..)` so NaN counts as bad; keep scanning instead of branching out early:
            // the loop stays branch-free and vectorises.
            bad |= !((*z >= lo) & (*z <= hi));
            *e = z - m;
        }
        if bad {
            return None;
        }
        let mut y = [0.0f32; N];
        if self.by_columns {
            tiled_product::<N, TILE>(&self.factor, &e, &mut y);
        } else {
            for (i, (yi, row)) in y.iter_mut().zip(&self.factor).enumerate() {
                let mut acc = 0.0f32;
                for (wij, ej) in row.iter().zip(&e).take(i + 1) {
                    acc += wij * ej;
                }
                *yi = acc;
            }
        }
        Some(libm::sqrtf(dot(&y, &y)))
    }

    /// The OOD cue of a scan.
    #[inline]
    pub fn evaluate(&self, ranges: &[f32; N]) -> CueReading {
        match self.distance(ranges) {
            Some(d) => CueReading::ok(logistic((d - self.mu_m) / self.delta_m)),
            None => CueReading::FAULT,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model4() -> OodModel<4> {
        // Sigma = diag(0.04, 0.01, 0.25, 1): W = diag(5, 10, 2, 1); one off-diagonal term.
        let mut w = [[0.0f32; 4]; 4];
        w[0][0] = 5.0;
        w[1][1] = 10.0;
        w[2][2] = 2.0;
        w[3][3] = 1.0;
        w[3][0] = 0.5;
        w[0][3] = 99.0; // above the diagonal: ignored and zeroed
        OodModel::new([0.5; 4], w, 1.0, 0.5).unwrap()
    }

    #[test]
    fn distance_hand_computed() {
        let m = model4();
        assert_eq!(m.whitening()[0][3], 0.0);
        // e = [0.1, -0.1, 0.5, 0.0]; y = [0.5, -1.0, 1.0, 0.05]; |y|^2 = 2.2525
        let d = m.distance(&[0.6, 0.4, 1.0, 0.5]).unwrap();
        assert!((d - libm::sqrtf(2.2525)).abs() < 1e-6, "{d}");
        let r = m.evaluate(&[0.6, 0.4, 1.0, 0.5]);
        let want = 1.0 / (1.0 + libm::expf(-(libm::sqrtf(2.2525) - 1.0) / 0.5));
        assert!((r.risk - want).abs() < 1e-6);
        assert!(!r.fault);
    }

    #[test]
    fn mean_scan_has_zero_distance() {
        let m = model4();
        assert_eq!(m.distance(&[0.5; 4]), Some(0.0));
    }

    #[test]
    fn bad_ranges_are_faults() {
        let m = model4();
        for bad in [f32::NAN, f32::INFINITY, -0.5, 1.5] {
            let mut z = [0.5; 4];
            z[2] = bad;
            assert_eq!(m.evaluate(&z), CueReading::FAULT);
        }
        // inside the tolerance is fine
        assert!(!m.evaluate(&[1.0005, 0.5, 0.5, -0.0005]).fault);
    }

    #[test]
    fn rejects_bad_models() {
        let w = [[0.0f32; 2]; 2];
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 1.0).is_err(), "zero diagonal");
        let mut w = [[1.0f32, 0.0], [0.0, 1.0]];
        assert!(OodModel::<2>::new([f32::NAN, 0.0], w, 1.0, 1.0).is_err());
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 0.0).is_err());
        w[1][0] = f32::INFINITY;
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 1.0).is_err());
        assert!(OodModel::<2>::isotropic(0.5, 0.0).is_err());
    }
}
