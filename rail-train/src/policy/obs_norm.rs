//! A fixed per-column affine map of the observation, `(s - shift) / scale`, that a
//! learner puts in front of its networks.

use serde::{Deserialize, Serialize};

/// A fixed per-column affine map of the observation, `(s - shift) / scale`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsNorm {
    /// `[obs_dim]` subtracted first (a mean).
    pub shift: Vec<f32>,
    /// `[obs_dim]` divided by next (a standard deviation), all positive.
    pub scale: Vec<f32>,
}

impl ObsNorm {
    /// Mean and standard deviation of each column of `rows` (row-major, `obs_dim` wide),
    /// the deviation floored at `min_scale` so that a column (nearly) constant in the
    /// sample does not blow up when it later moves.
    pub fn fit(rows: &[f32], obs_dim: usize, min_scale: f32) -> Self {
        let n = (rows.len() / obs_dim).max(1) as f64;
        let mut mean = vec![0.0f64; obs_dim];
        for r in rows.chunks_exact(obs_dim) {
            for (m, &x) in mean.iter_mut().zip(r) {
                *m += x as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; obs_dim];
        for r in rows.chunks_exact(obs_dim) {
            for ((v, &x), &m) in var.iter_mut().zip(r).zip(&mean) {
                *v += (x as f64 - m).powi(2);
            }
        }
        Self {
            shift: mean.iter().map(|&m| m as f32).collect(),
            scale: var.iter().map(|&v| ((v / n).sqrt() as f32).max(min_scale)).collect(),
        }
    }

    /// Map the rows of `src` into `dst` (cleared first).
    pub fn apply(&self, src: &[f32], dst: &mut Vec<f32>) {
        let d = self.shift.len();
        dst.clear();
        dst.extend(
            src.chunks_exact(d)
                .flat_map(|r| r.iter().zip(&self.shift).zip(&self.scale).map(|((&x, &m), &s)| (x - m) / s)),
        );
    }

    /// Whether the map fits `obs_dim` columns with finite shifts and finite positive
    /// scales; the reason when not.
    pub fn check(&self, obs_dim: usize) -> Result<(), String> {
        if self.shift.len() != obs_dim || self.scale.len() != obs_dim {
            return Err(format!("{} / {} columns, needs {obs_dim}", self.shift.len(), self.scale.len()));
        }
        if !self.shift.iter().all(|v| v.is_finite()) || !self.scale.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err("a non-finite or non-positive entry (shift finite, scale finite and > 0)".into());
        }
        Ok(())
    }
}

/// `obs` as a learner's networks see it: standardised into `buf` when there is a map,
/// else itself.
pub fn standardised<'a>(norm: &Option<ObsNorm>, obs: &'a [f32], buf: &'a mut Vec<f32>) -> &'a [f32] {
    match norm {
        Some(n) => {
            n.apply(obs, buf);
            buf
        }
        None => obs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_matches_hand_computed_values() {
        // Columns: [1, 3] -> mean 2, sd 1; [5, 5] -> mean 5, sd 0 floored to 0.5.
        let n = ObsNorm::fit(&[1.0, 5.0, 3.0, 5.0], 2, 0.5);
        assert_eq!(n.shift, vec![2.0, 5.0]);
        assert_eq!(n.scale, vec![1.0, 0.5]);
        let mut out = Vec::new();
        n.apply(&[4.0, 6.0, 2.0, 4.0], &mut out);
        assert_eq!(out, vec![2.0, 2.0, 0.0, -2.0]);
        assert!(n.check(2).is_ok());
        assert!(n.check(3).unwrap_err().contains("needs 3"));
        assert!(ObsNorm { scale: vec![1.0, 0.0], ..n }.check(2).is_err());
    }
}
