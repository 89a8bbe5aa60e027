//! The expert as a stochastic policy: a diagonal Gaussian over `(steer, accel)` whose mean
//! is the privileged [`Expert`]'s action, so that "how likely is this action under the
//! expert" has a number, the quantity PVP's and EGPO's simulated humans threshold.
//!
//! # The distribution
//!
//! `pi_E(a | s) = N(steer; mu_s, sigma_s^2) * N(accel; mu_a, sigma_a^2)` with
//! `mu = expert(s)` and a state-independent standard deviation per channel
//! ([`ExpertPolicyConfig`]). The defaults are the standard deviations of the PPO expert
//! PVP's fake human uses (its `log_std` parameter, -1.9915 and -0.7803: `exp` = 0.1365 on
//! steer, 0.4583 on accel), in the same normalised `[-1, 1]` units. Steering is judged
//! about three times more tightly than the pedal, as in that expert: a steering error
//! sends the car off the lane within a second, a pedal error of the same size only
//! changes the speed a little.
//!
//! [`ExpertPolicy::density`] is a density, not a probability: it can exceed 1 (its peak
//! is `1 / (2 pi sigma_s sigma_a)` = 2.544 with the defaults). With the defaults and
//! PVP's threshold 0.05 an action is "unlikely" beyond the Mahalanobis radius
//! `sqrt(2 ln(2.544 / 0.05))` = 2.80, e.g. a pure steering offset of 0.383 or a pure
//! pedal offset of 1.28.
//!
//! # Clipped actions
//!
//! The vehicle executes the saturated action (`[-1, 1]` per channel, a NaN channel
//! becomes 0). With [`ExpertPolicyConfig::clip`] (the default) the action is saturated
//! first and the density is the *unclipped* Gaussian's density at that point: an agent
//! is judged on what the car would do, so a raw action of 3 is treated as the 1 the
//! actuator applies, not as an extreme action. This is not the density of the clipped
//! random variable (which has point masses on the bounds); like PVP, which evaluates its
//! expert's plain Gaussian at the agent's action as given (that agent's actions are
//! already inside the box, squashed by `tanh`), no mass is moved to the bounds. The mean
//! is the expert's action, which is always inside the box. Without `clip` the raw action
//! is evaluated as given, and a non-finite channel has density 0.
//!
//! [`ExpertPolicy::sample`] draws `mu + sigma * z` (Box-Muller from the crate's seeded
//! [`Rng`]) and saturates it when `clip` is on, so a sample is an executable action.

use crate::driving::DrivingEnv;
#[cfg(doc)]
use crate::expert::Expert;
use crate::rng::Rng;
use rail_core::Action;

/// `ln(2 pi)`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Parameters of the [`ExpertPolicy`]. Validated by [`ExpertPolicyConfig::validate`].
///
/// With the feature `serde` it (de)serialises as itself; missing keys take the
/// [`Default`] values and unknown keys are errors.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct ExpertPolicyConfig {
    /// Standard deviation on the steering channel (normalised units, `> 0`, finite).
    pub steer_std: f32,
    /// Standard deviation on the accel channel (normalised units, `> 0`, finite).
    pub accel_std: f32,
    /// Saturate an action to `[-1, 1]^2` before evaluating it, and saturate samples
    /// (module docs).
    pub clip: bool,
}

impl Default for ExpertPolicyConfig {
    fn default() -> Self {
        Self { steer_std: 0.1365, accel_std: 0.4583, clip: true }
    }
}

/// An expert-policy parameter that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid expert policy config: `{field}` = {value}: {reason}")]
pub struct ExpertPolicyConfigError {
    /// The offending field.
    pub field: &'static str,
    /// Its value, printed.
    pub value: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl ExpertPolicyConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ExpertPolicyConfigError> {
        // Below 1e-4 the log-density of any realistic offset underflows to -inf in f64
        // after exponentiation, and the test degenerates to "equal to the expert".
        for (field, v) in [("steer_std", self.steer_std), ("accel_std", self.accel_std)] {
            if !v.is_finite() || v < 1e-4 {
                return Err(ExpertPolicyConfigError {
                    field,
                    value: v.to_string(),
                    reason: "must be finite and at least 1e-4",
                });
            }
        }
        Ok(())
    }
}

/// The expert as a diagonal Gaussian policy (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ExpertPolicy {
    cfg: ExpertPolicyConfig,
}

impl ExpertPolicy {
    /// A policy with `cfg`; fails on an invalid config.
    pub fn new(cfg: ExpertPolicyConfig) -> Result<Self, ExpertPolicyConfigError> {
        cfg.validate()?;
        Ok(Self { cfg })
    }

    /// The config.
    pub fn config(&self) -> &ExpertPolicyConfig {
        &self.cfg
    }

    /// The mean in the state of `env`: the privileged expert's action.
    pub fn mean(&self, env: &DrivingEnv) -> Action {
        env.expert_action()
    }

    /// The point at which `a` is evaluated (saturated when `clip` is on).
    fn point(&self, a: Action) -> Action {
        if self.cfg.clip {
            a.saturate()
        } else {
            a
        }
    }

    /// Squared Mahalanobis distance of `a` from `mean`, `sum ((a_i - mu_i) / sigma_i)^2`
    /// (after clipping when on); `+inf` for a non-finite unclipped channel.
    pub fn mahalanobis_sq(&self, mean: Action, a: Action) -> f64 {
        let p = self.point(a);
        let zs = (p.steer as f64 - mean.steer as f64) / self.cfg.steer_std as f64;
        let za = (p.accel as f64 - mean.accel as f64) / self.cfg.accel_std as f64;
        let m = zs * zs + za * za;
        if m.is_nan() {
            f64::INFINITY
        } else {
            m
        }
    }

    /// `ln pi_E(a)` for the expert's action `mean`: the sum over both channels of
    /// `-(a_i - mu_i)^2 / (2 sigma_i^2) - ln sigma_i - ln(2 pi) / 2`.
    pub fn log_prob(&self, mean: Action, a: Action) -> f64 {
        let norm = libm::log(self.cfg.steer_std as f64) + libm::log(self.cfg.accel_std as f64) + LN_2PI;
        -0.5 * self.mahalanobis_sq(mean, a) - norm
    }

    /// `pi_E(a) = exp(log_prob)`, a density (it can exceed 1; module docs).
    pub fn density(&self, mean: Action, a: Action) -> f64 {
        libm::exp(self.log_prob(mean, a))
    }

    /// [`Self::log_prob`] with the mean taken from `env`.
    pub fn log_prob_in(&self, env: &DrivingEnv, a: Action) -> f64 {
        self.log_prob(self.mean(env), a)
    }

    /// [`Self::density`] with the mean taken from `env`.
    pub fn density_in(&self, env: &DrivingEnv, a: Action) -> f64 {
        self.density(self.mean(env), a)
    }

    /// The peak density, `1 / (2 pi sigma_s sigma_a)`, reached at the mean.
    pub fn peak_density(&self) -> f64 {
        libm::exp(-(libm::log(self.cfg.steer_std as f64) + libm::log(self.cfg.accel_std as f64) + LN_2PI))
    }

    /// An action drawn from the policy around `mean` (saturated when `clip` is on).
    pub fn sample(&self, mean: Action, rng: &mut Rng) -> Action {
        let (z0, z1) = standard_normal_pair(rng);
        let a = Action::new(
            (mean.steer as f64 + self.cfg.steer_std as f64 * z0) as f32,
            (mean.accel as f64 + self.cfg.accel_std as f64 * z1) as f32,
        );
        self.point(a)
    }

    /// [`Self::sample`] with the mean taken from `env`.
    pub fn sample_in(&self, env: &DrivingEnv, rng: &mut Rng) -> Action {
        self.sample(self.mean(env), rng)
    }
}

/// Two independent standard normal draws (Box-Muller; `1 - u` keeps the log finite).
pub fn standard_normal_pair(rng: &mut Rng) -> (f64, f64) {
    let u1 = 1.0 - rng.unit();
    let u2 = rng.unit();
    let r = libm::sqrt(-2.0 * libm::log(u1));
    let t = 2.0 * core::f64::consts::PI * u2;
    (r * libm::cos(t), r * libm::sin(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pol(s: f32, a: f32, clip: bool) -> ExpertPolicy {
        ExpertPolicy::new(ExpertPolicyConfig { steer_std: s, accel_std: a, clip }).unwrap()
    }

    #[test]
    fn density_matches_hand_values() {
        // sigma = (0.5, 0.25): peak 1 / (2 pi * 0.125) = 4 / pi = 1.2732395.
        let p = pol(0.5, 0.25, true);
        let mu = Action::new(0.2, -0.4);
        assert!((p.density(mu, mu) - 1.273_239_5).abs() < 1e-6);
        assert!((p.peak_density() - 1.273_239_5).abs() < 1e-6);
        // One sigma on steer: peak * exp(-1/2) = 0.7722588.
        assert!((p.density(mu, Action::new(0.7, -0.4)) - 0.772_258_8).abs() < 1e-6);
        // One sigma on each: peak * exp(-1) = 0.4683987; log = ln(4 / pi) - 1 = -0.7584355.
        let a = Action::new(-0.3, -0.15);
        assert!((p.density(mu, a) - 0.468_398_7).abs() < 1e-6);
        assert!((p.log_prob(mu, a) - (-0.758_435_5)).abs() < 1e-6);
        // The f32 channels carry ~1e-8 of rounding.
        assert!((p.mahalanobis_sq(mu, a) - 2.0).abs() < 1e-6);
    }

    #[test]
    fn pvp_defaults_and_threshold() {
        let p = ExpertPolicy::default();
        // 1 / (2 pi 0.1365 0.4583) = 2.5442.
        assert!((p.peak_density() - 2.544_2).abs() < 1e-3, "{}", p.peak_density());
        // The 0.05 threshold sits at Mahalanobis radius sqrt(2 ln(2.5442 / 0.05)) = 2.8034,
        // a pure steering offset of 0.3827: 0.38 passes, 0.39 does not.
        let mu = Action::new(0.1, 0.3);
        assert!(p.density(mu, Action::new(0.48, 0.3)) > 0.05);
        assert!(p.density(mu, Action::new(0.49, 0.3)) < 0.05);
        // A pedal offset of 1.2 passes, 1.3 does not.
        assert!(p.density(mu, Action::new(0.1, -0.9)) > 0.05);
        assert!(p.density(mu, Action::new(0.1, -1.0)) < 0.05);
    }

    #[test]
    fn clipping_judges_the_executed_action() {
        let mu = Action::new(0.9, 0.0);
        let clip = pol(0.5, 0.5, true);
        let raw = pol(0.5, 0.5, false);
        // 3.0 executes as 1.0: one fifth of a sigma away once clipped, four sigma raw.
        assert_eq!(clip.log_prob(mu, Action::new(3.0, 0.0)), clip.log_prob(mu, Action::new(1.0, 0.0)));
        assert!((clip.mahalanobis_sq(mu, Action::new(3.0, 0.0)) - 0.04).abs() < 1e-6);
        assert!((raw.mahalanobis_sq(mu, Action::new(3.0, 0.0)) - 17.64).abs() < 1e-4);
        // A NaN channel executes as 0 when clipped; unclipped it has no density.
        assert_eq!(clip.density(mu, Action::new(f32::NAN, 0.0)), clip.density(mu, Action::new(0.0, 0.0)));
        assert_eq!(raw.density(mu, Action::new(f32::NAN, 0.0)), 0.0);
    }

    #[test]
    fn samples_have_the_configured_moments_and_are_seeded() {
        let p = pol(0.2, 0.4, false);
        let mu = Action::new(0.1, -0.2);
        let mut rng = Rng::new(7, 0);
        let n = 20_000;
        let (mut s1, mut s2, mut a1, mut a2) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let x = p.sample(mu, &mut rng);
            s1 += x.steer as f64;
            s2 += (x.steer as f64).powi(2);
            a1 += x.accel as f64;
            a2 += (x.accel as f64).powi(2);
        }
        let n = n as f64;
        let (ms, ma) = (s1 / n, a1 / n);
        let (sd_s, sd_a) = ((s2 / n - ms * ms).sqrt(), (a2 / n - ma * ma).sqrt());
        // Standard errors: 0.2 / sqrt(2e4) = 0.0014, 0.4 / sqrt(2e4) = 0.0028.
        assert!((ms - 0.1).abs() < 0.006 && (ma + 0.2).abs() < 0.012, "{ms} {ma}");
        assert!((sd_s - 0.2).abs() < 0.006 && (sd_a - 0.4).abs() < 0.012, "{sd_s} {sd_a}");
        let mut r1 = Rng::new(3, 1);
        let mut r2 = Rng::new(3, 1);
        assert_eq!(p.sample(mu, &mut r1), p.sample(mu, &mut r2));
        // Clipped samples stay in the box.
        let c = pol(2.0, 2.0, true);
        for _ in 0..1000 {
            let x = c.sample(mu, &mut rng);
            assert!(x.steer.abs() <= 1.0 && x.accel.abs() <= 1.0);
        }
    }

    #[test]
    fn bad_std_is_named() {
        let e = ExpertPolicy::new(ExpertPolicyConfig { accel_std: 0.0, ..Default::default() }).unwrap_err();
        assert_eq!((e.field, e.value.as_str()), ("accel_std", "0"));
        let e = ExpertPolicyConfig { steer_std: f32::NAN, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "steer_std");
    }
}
