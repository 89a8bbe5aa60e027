//! Seeded synthetic data for tests, examples and bring-up: correlated Gaussian LiDAR
//! scans with a known covariance, the sector spoof of a LiDAR attack, and a short
//! driving stream for the controller.
//!
//! Same seed, same data (ChaCha8). Not a simulator: use rail-sim for that.

use nalgebra::DMatrix;
use rail_core::{Action, CueInputs, StepInput, Threat};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Clean scans `z = clamp(mu + L g, 0, 1)`, `g ~ N(0, I)`, with a corridor-like mean
/// profile (walls to the sides, open road ahead and behind) and beam correlation
/// `Sigma_ij = s_i s_j rho^dist(i, j)` (circular beam distance, `rho = 0.7`,
/// `s_i` between 0.03 and 0.06). The clamp is almost never active (the mean stays
/// at least 0.35 away from both ends, well over five standard deviations).
#[derive(Clone, Debug)]
pub struct SyntheticLidar<const N: usize = 72> {
    mean: [f64; N],
    cov: DMatrix<f64>,
    chol: DMatrix<f64>,
    rng: ChaCha8Rng,
}

/// A standard normal deviate (Box-Muller; one of the pair is dropped for simplicity).
pub fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl<const N: usize> SyntheticLidar<N> {
    /// A generator with seed `seed`.
    pub fn new(seed: u64) -> Self {
        let theta = |i: usize| std::f64::consts::TAU * i as f64 / N as f64;
        let mean = core::array::from_fn(|i| 0.6 + 0.25 * theta(i).cos().powi(2) - 0.1 * theta(i).sin().abs());
        let sd = |i: usize| 0.03 + 0.03 * (0.5 + 0.5 * (3.0 * theta(i)).sin());
        let cov = DMatrix::from_fn(N, N, |i, j| {
            let d = i.abs_diff(j).min(N - i.abs_diff(j));
            sd(i) * sd(j) * 0.7f64.powi(d as i32)
        });
        // rho^|d| on a ring is positive definite for rho < 1; a tiny ridge guards rounding.
        let ridged = &cov + DMatrix::identity(N, N) * 1e-12;
        let chol = ridged.cholesky().map(|c| c.l()).unwrap_or_else(|| DMatrix::identity(N, N) * 0.03);
        Self { mean, cov, chol, rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// The true mean of the (unclamped) distribution.
    pub fn true_mean(&self) -> &[f64; N] {
        &self.mean
    }

    /// The true covariance.
    pub fn true_covariance(&self) -> &DMatrix<f64> {
        &self.cov
    }

    /// The next clean scan.
    pub fn scan(&mut self) -> [f32; N] {
        let g: Vec<f64> = (0..N).map(|_| gaussian(&mut self.rng)).collect();
        core::array::from_fn(|i| {
            let mut x = self.mean[i];
            for (j, gj) in g.iter().enumerate().take(i + 1) {
                x += self.chol[(i, j)] * gj;
            }
            x.clamp(0.0, 1.0) as f32
        })
    }

    /// `scan` with beams `start .. start + width` (wrapping around) replaced by `range`:
    /// what a LiDAR spoofer injecting a phantom object at a short range does.
    pub fn spoof_sector(scan: &[f32; N], start: usize, width: usize, range: f32) -> [f32; N] {
        let mut s = *scan;
        for k in 0..width.min(N) {
            s[(start + k) % N] = range;
        }
        s
    }
}

/// One tick of a recorded input stream: the step input and the takeover flag passed
/// to `feedback`.
pub type StreamTick<const N: usize = 72> = (StepInput<N>, bool);

/// A deterministic synthetic drive of `ticks` ticks for exercising the controller: open
/// road, a closing lead vehicle (TTC risk), a curvature-tracking fault, a LiDAR spoof
/// (OOD risk), a few human takeovers, and a handful of corrupted inputs (NaN action,
/// NaN range) so every flag shows up.
pub fn drive(seed: u64, ticks: usize) -> Vec<StreamTick<72>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut lidar = SyntheticLidar::<72>::new(seed ^ 0x5eed);
    let mut out = Vec::with_capacity(ticks);
    let mut gap = 60.0f32;
    for t in 0..ticks {
        let phase = (t * 8 / ticks.max(1)) as u32; // eight phases over the drive
        let speed = 12.0 + 2.0 * (t as f32 * 0.05).sin();
        let mut cues = CueInputs::<72> {
            kappa_plan: 0.01 * (t as f32 * 0.02).sin(),
            yaw_rate: 0.0,
            speed,
            threat: None,
            ranges: lidar.scan(),
        };
        cues.yaw_rate = cues.kappa_plan * speed + 0.005 * gaussian(&mut rng) as f32;
        match phase {
            1 | 2 => {
                // a lead vehicle brakes ahead of us
                gap = (gap - 0.6).max(2.0);
                cues.threat = Some(Threat { gap, closing_speed: 6.0 });
            }
            3 => {
                gap = 60.0;
                // steering actuator drifting: executed curvature departs from the plan
                cues.yaw_rate += 0.9;
            }
            5 => cues.ranges = SyntheticLidar::spoof_sector(&cues.ranges, 66, 12, 0.04),
            _ => {}
        }
        let mut action = Action::new(0.2 * gaussian(&mut rng) as f32, 0.3 + 0.1 * gaussian(&mut rng) as f32);
        if t % 97 == 13 {
            action.steer = f32::NAN;
        }
        if t % 151 == 40 {
            cues.ranges[10] = f32::NAN;
        }
        let takeover = phase == 2 && t % 23 == 0;
        let human = if takeover { Some(Action::new(0.0, -0.8)) } else { None };
        out.push((StepInput { cues, action, human }, takeover));
    }
    out
}
