//! The softmax linear contextual bandit that picks a shield and its gain.
//!
//! Arm `k` scores the cue vector linearly, `z_k = theta_k . c_t`, and is drawn with
//! probability `p_k = exp(z_k / T) / sum_j exp(z_j / T)`. The temperature `T` anneals
//! geometrically with every update down to a floor, so selection sharpens as evidence
//! accumulates but never becomes a hard argmax (which would chatter at boundaries).
//!
//! Update (local: only the chosen arm moves):
//! `theta_k <- clip(theta_k + eta (f - b) c_t, -theta_max, theta_max)`,
//! with feedback `f = 1[no takeover within Delta] - lambda |a~ - a|` and a baseline `b`.
//! The paper's rule is the case `b = 0`; with `b = 0` a failure (`f <= 0`) barely
//! moves the arm away, so the default `b = 0.5` makes success pull the arm toward
//! contexts like `c_t` and failure push it away by the same amount. Clipping keeps the
//! parameters bounded under any feedback sequence.

use crate::config::{ConfigError, ConfigErrorKind, ConfigField};
use crate::rng::Pcg32;
use crate::state::{StateError, StateField};

/// One arm: a shield of the library and the gain it acts with.
///
/// Serialised with the shield as its [`StandardShields::NAMES`](crate::StandardShields::NAMES)
/// name when it has one, else as its index; either reads back.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C)]
pub struct Arm {
    /// Index into the shield set.
    #[cfg_attr(feature = "serde", serde(with = "shield_name"))]
    pub shield: u8,
    /// Gain in `[0, 1]`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub gain: f32,
}

/// Validated bandit parameters for `K` arms.
///
/// With the feature `serde`, every key is optional (the [`BanditConfig::standard`]
/// value, so only for `K = 9`), unknown keys are errors, and `arms` and `theta0` must
/// have exactly `K` entries.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields, bound(deserialize = "BanditConfig<K>: Default"))
)]
#[repr(C)]
pub struct BanditConfig<const K: usize = 9> {
    /// The arms.
    #[cfg_attr(
        feature = "serde",
        serde(serialize_with = "crate::serde_fixed::array", deserialize_with = "crate::serde_fixed::de_array")
    )]
    pub arms: [Arm; K],
    /// Initial parameters `theta_k`, one row per arm, one column per cue.
    #[cfg_attr(
        feature = "serde",
        serde(serialize_with = "crate::serde_fixed::floats", deserialize_with = "crate::serde_fixed::de_array")
    )]
    pub theta0: [[f32; 3]; K],
    /// Learning rate `eta`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub learning_rate: f32,
    /// Feedback baseline `b`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub baseline: f32,
    /// Bound on every `|theta_kj|`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub theta_max: f32,
    /// Initial softmax temperature.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub temperature: f32,
    /// Temperature floor.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub temperature_min: f32,
    /// Factor applied to the temperature after each update, in `(0, 1]`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub temperature_decay: f32,
    /// Effort penalty `lambda` per unit of `|a~ - a|`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub effort_penalty: f32,
    /// Feedback horizon `Delta`, ticks: a decision succeeds if no takeover follows within it.
    pub horizon: u16,
    /// Seed of the sampling generator.
    pub seed: u64,
}

/// Gains of the default arms, low to high.
pub const DEFAULT_GAINS: [f32; 3] = [0.35, 0.65, 1.0];

impl BanditConfig<9> {
    /// The default library of nine arms: each of the three standard shields at the three
    /// [`DEFAULT_GAINS`], arm `k = 3 * shield + gain_level`. Each arm starts with a prior
    /// weight of 2 on the cue its shield answers (steering guard <- curvature, brake bias
    /// <- TTC, speed cap <- OOD) and zero elsewhere, so the shield matching the dominant
    /// cue is favoured before any feedback.
    pub fn standard() -> Self {
        let arms = core::array::from_fn(|k| Arm { shield: (k / 3) as u8, gain: DEFAULT_GAINS[k % 3] });
        let theta0 = core::array::from_fn(|k| {
            let mut t = [0.0; 3];
            t[k / 3] = 2.0;
            t
        });
        Self {
            arms,
            theta0,
            learning_rate: 0.1,
            baseline: 0.5,
            theta_max: 8.0,
            temperature: 1.0,
            temperature_min: 0.1,
            temperature_decay: 0.999,
            effort_penalty: 0.1,
            horizon: 20,
            seed: 0x5241_494c, // "RAIL"
        }
    }
}

impl Default for BanditConfig<9> {
    fn default() -> Self {
        Self::standard()
    }
}

impl<const K: usize> BanditConfig<K> {
    /// Check every parameter; `shields` is the size of the shield set the arms index
    /// and `ring` the capacity of the pending-decision ring.
    pub fn validate(&self, shields: usize, ring: usize) -> Result<(), ConfigError> {
        use ConfigErrorKind::*;
        use ConfigField as F;
        let e = ConfigError::new;
        if K == 0 || K > 255 {
            return Err(e(F::BanditArms, OutOfRange));
        }
        for (k, arm) in self.arms.iter().enumerate() {
            if usize::from(arm.shield) >= shields {
                return Err(ConfigError::at(F::BanditArmsShield, k, OutOfRange));
            }
            if !(arm.gain >= 0.0 && arm.gain <= 1.0) {
                return Err(ConfigError::at(F::BanditArmsGain, k, OutOfRange));
            }
        }
        crate::config::positive(self.theta_max, F::BanditThetaMax)?;
        for (k, t) in self.theta0.iter().enumerate() {
            if !t.iter().all(|t| t.is_finite() && t.abs() <= self.theta_max) {
                return Err(ConfigError::at(F::BanditTheta0, k, OutOfRange));
            }
        }
        if !(self.learning_rate.is_finite() && self.learning_rate >= 0.0 && self.learning_rate <= 10.0) {
            return Err(e(F::BanditLearningRate, OutOfRange));
        }
        if !(self.baseline.is_finite() && self.baseline.abs() <= 10.0) {
            return Err(e(F::BanditBaseline, OutOfRange));
        }
        if !(self.temperature_min.is_finite() && self.temperature_min >= 1e-3) {
            return Err(e(F::BanditTemperatureMin, OutOfRange));
        }
        if !(self.temperature.is_finite() && self.temperature >= self.temperature_min && self.temperature <= 1e3) {
            return Err(e(F::BanditTemperature, OutOfRange));
        }
        if !(self.temperature_decay > 0.0 && self.temperature_decay <= 1.0) {
            return Err(e(F::BanditTemperatureDecay, OutOfRange));
        }
        if !(self.effort_penalty.is_finite() && self.effort_penalty >= 0.0 && self.effort_penalty <= 10.0) {
            return Err(e(F::BanditEffortPenalty, OutOfRange));
        }
        if self.horizon == 0 || usize::from(self.horizon) > ring {
            return Err(e(F::BanditHorizon, OutOfRange));
        }
        Ok(())
    }
}

/// serde form of [`Arm::shield`]: a standard shield's name or any index.
#[cfg(feature = "serde")]
mod shield_name {
    use crate::StandardShields;
    use core::fmt;
    use serde::de::{self, Visitor};
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(shield: &u8, s: S) -> Result<S::Ok, S::Error> {
        match StandardShields::NAMES.get(usize::from(*shield)) {
            Some(n) => s.serialize_str(n),
            None => s.serialize_u8(*shield),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u8, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = u8;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a shield index 0..=255 or a standard shield's name (")?;
                for (i, n) in StandardShields::NAMES.iter().enumerate() {
                    write!(f, "{}\"{n}\"", if i > 0 { ", " } else { "" })?;
                }
                f.write_str(")")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<u8, E> {
                u8::try_from(v).map_err(|_| E::invalid_value(de::Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<u8, E> {
                u8::try_from(v).map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &self))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<u8, E> {
                StandardShields::NAMES
                    .iter()
                    .position(|n| *n == v)
                    .and_then(|i| u8::try_from(i).ok())
                    .ok_or_else(|| E::invalid_value(de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_any(V)
    }
}

/// The bandit's mutable state: parameters, temperature and generator.
///
/// With the feature `serde` it (de)serialises with the parameters one row per arm, the
/// layout of [`BanditConfig::theta0`] (not the cue-major layout it computes with), and
/// floats that read back bit for bit.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(from = "BanditStateData<K>", into = "BanditStateData<K>")
)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BanditState<const K: usize = 9> {
    /// `theta_kj` at `[j][k]`: one row per cue, so that the scores of all arms are
    /// three vector multiply-adds over contiguous rows (stored one row per arm, they
    /// would need shuffles to gather).
    theta: [[f32; K]; 3],
    temperature: f32,
    rng: Pcg32,
    updates: u32,
}

/// The serialised form of [`BanditState`]: the parameters one row per arm.
#[cfg(feature = "serde")]
#[derive(Clone, Copy, serde::Serialize, serde::Deserialize)]
#[serde(rename = "BanditState", deny_unknown_fields)]
struct BanditStateData<const K: usize> {
    #[serde(serialize_with = "crate::serde_fixed::floats", deserialize_with = "crate::serde_fixed::de_array2")]
    theta: [[f32; 3]; K],
    #[serde(serialize_with = "crate::serde_fixed::float")]
    temperature: f32,
    rng: Pcg32,
    updates: u32,
}

#[cfg(feature = "serde")]
impl<const K: usize> From<BanditState<K>> for BanditStateData<K> {
    fn from(s: BanditState<K>) -> Self {
        Self { theta: s.theta(), temperature: s.temperature, rng: s.rng, updates: s.updates }
    }
}

#[cfg(feature = "serde")]
impl<const K: usize> From<BanditStateData<K>> for BanditState<K> {
    fn from(d: BanditStateData<K>) -> Self {
        let theta = core::array::from_fn(|j| core::array::from_fn(|k| d.theta[k][j]));
        Self { theta, temperature: d.temperature, rng: d.rng, updates: d.updates }
    }
}

/// Scores and the sampled arm of one selection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Selection {
    /// The chosen arm.
    pub arm: u8,
    /// Its probability under the softmax.
    pub probability: f32,
}

impl<const K: usize> BanditState<K> {
    /// Fresh state from a validated config.
    pub fn new(cfg: &BanditConfig<K>) -> Self {
        let theta = core::array::from_fn(|j| core::array::from_fn(|k| cfg.theta0[k][j]));
        Self { theta, temperature: cfg.temperature, rng: Pcg32::new(cfg.seed, 0x6261_6e64), updates: 0 }
    }

    /// Parameters, one row per arm (the layout of [`BanditConfig::theta0`]; a copy).
    pub fn theta(&self) -> [[f32; 3]; K] {
        core::array::from_fn(|k| core::array::from_fn(|j| self.theta[j][k]))
    }

    /// Current temperature.
    pub fn temperature(&self) -> f32 {
        self.temperature
    }

    /// Number of updates so far.
    pub fn updates(&self) -> u32 {
        self.updates
    }

    /// Whether this state is one `cfg` can reach: every parameter finite and within
    /// `theta_max`, the temperature between the floor and the initial temperature, and
    /// the generator's increment odd (as every PCG32 stream's is).
    pub(crate) fn check(&self, cfg: &BanditConfig<K>) -> Result<(), StateError> {
        let bound = cfg.theta_max;
        if !self.theta.iter().flatten().all(|t| *t >= -bound && *t <= bound) {
            return Err(StateError::new(StateField::BanditTheta));
        }
        if !(self.temperature >= cfg.temperature_min && self.temperature <= cfg.temperature) {
            return Err(StateError::new(StateField::BanditTemperature));
        }
        if !self.rng.is_valid() {
            return Err(StateError::new(StateField::BanditRng));
        }
        Ok(())
    }

    /// Linear scores `z_k = theta_k . c` of every arm.
    #[inline]
    pub fn scores(&self, c: &[f32; 3]) -> [f32; K] {
        let [t0, t1, t2] = &self.theta;
        let mut z = [0.0f32; K];
        for (((zk, a), b), d) in z.iter_mut().zip(t0).zip(t1).zip(t2) {
            *zk = a * c[0] + b * c[1] + d * c[2];
        }
        z
    }

    /// Draw an arm from the softmax of `scores / T`.
    ///
    /// Shifted by the maximum score so `exp` never overflows. A non-finite score (only
    /// possible from a non-finite context, which the controller never passes) gets
    /// weight zero; if no score is finite, arm 0 is returned with probability `1 / K`.
    ///
    /// The arithmetic is laid out for a short dependency chain from the scores to the
    /// arm, since it sits at the end of the tick's: the maximum is a pairwise tree, and
    /// the running sums are taken in groups of [`PREFIX_GROUP`] arms that are summed side
    /// by side and then offset by the total of the groups before them.
    #[inline]
    pub fn sample(&mut self, scores: &[f32; K]) -> Selection {
        let mut rng = self.rng;
        let sel = self.sample_with(&mut rng, scores);
        self.rng = rng;
        sel
    }

    /// [`BanditState::sample`] drawing from `rng` instead of the state's own generator,
    /// which is left as it is: how a tick is proposed without changing the state.
    #[inline]
    pub fn sample_with(&self, rng: &mut Pcg32, scores: &[f32; K]) -> Selection {
        let mut z = [0.0f32; K];
        for (zk, s) in z.iter_mut().zip(scores) {
            *zk = if s.is_finite() { *s } else { f32::NEG_INFINITY };
        }
        let zmax = max_tree(&z);
        let inv_t = 1.0 / self.temperature;
        let mut w = [0.0f32; K];
        for (wk, zk) in w.iter_mut().zip(&z) {
            *wk = (zk - zmax) * inv_t;
        }
        crate::math::exp_in_place(&mut w);
        let prefix = grouped_prefix(&w);
        let total = prefix.last().copied().unwrap_or(0.0);
        // `!(>)`: no finite score leaves NaN weights, which must land here too.
        if !(total > 0.0) {
            return Selection { arm: 0, probability: 1.0 / K as f32 };
        }
        // `u < total` always: the draw is at most `1 - 2^-24`, and the total is at least 1
        // (the best arm's weight is `exp(0) = 1`), so the exact product is at least half
        // an ulp of `total` below it, and rounds below it too (a tie only when `total` is a
        // power of two, where the spacing below is half as wide and the product exact).
        // `u_is_below_every_total` checks every total in `[1, 256)`.
        let u = rng.next_f32() * total;
        // The drawn arm is the first whose interval ends above `u`, that is the number of
        // intervals ending at or below it (no data-dependent branch to mispredict). The
        // running sums never decrease and the last is `total > u`, so that number is at
        // most `K - 1`; an arm of weight zero repeats the sum before it exactly, so its
        // interval is empty and it is never first. (No fallback for `u` at the top end:
        // it cannot be there, and tracking the last positive weight cost the draw a
        // stall on its weights' round trip through memory.)
        let below = prefix.iter().map(|p| usize::from(*p <= u)).sum::<usize>();
        let arm = below.min(K - 1);
        let probability = w.get(arm).copied().unwrap_or(0.0) / total;
        Selection { arm: arm as u8, probability }
    }

    /// Score the cue vector `c` into `scores` and draw an arm: [`BanditState::sample`]
    /// of [`BanditState::scores`]`(c)`, the same draw.
    #[inline]
    pub fn select(&mut self, c: &[f32; 3], scores: &mut [f32; K]) -> Selection {
        let mut rng = self.rng;
        let sel = self.select_with(&mut rng, c, scores);
        self.rng = rng;
        sel
    }

    /// [`BanditState::select`] drawing from `rng`, the state left as it is (see
    /// [`BanditState::sample_with`]).
    ///
    /// The controller's path. Out of line, so the draw's code does not depend on the
    /// tick around it, and taking the context rather than the scores: scores passed to an
    /// out-of-line `sample` through memory come back in loads that straddle the stores
    /// that wrote them, which defeats store-to-load forwarding. Inlined on Arm, where the
    /// call and its register spills cost more than they buy.
    #[cfg_attr(target_arch = "arm", inline)]
    #[cfg_attr(not(target_arch = "arm"), inline(never))]
    pub fn select_with(&self, rng: &mut Pcg32, c: &[f32; 3], scores: &mut [f32; K]) -> Selection {
        let z = self.scores(c);
        *scores = z;
        self.sample_with(rng, &z)
    }

    /// The sampling generator.
    pub fn rng(&self) -> &Pcg32 {
        &self.rng
    }

    /// Replace the sampling generator (a committed tick's draw).
    #[inline]
    pub(crate) fn set_rng(&mut self, rng: Pcg32) {
        self.rng = rng;
    }

    /// Move arm `arm` by `eta (f - b) c`, clip, and anneal the temperature.
    #[inline]
    pub fn update(&mut self, cfg: &BanditConfig<K>, arm: u8, c: &[f32; 3], feedback: f32) {
        let step = cfg.learning_rate * (feedback - cfg.baseline);
        for (row, cj) in self.theta.iter_mut().zip(c) {
            if let Some(tj) = row.get_mut(usize::from(arm)) {
                let x = *tj + step * cj;
                *tj = crate::math::clamp_nan_lo(x, -cfg.theta_max, cfg.theta_max);
                // clamp_nan_lo maps NaN to -theta_max; NaN is impossible with validated
                // config and unit-range context, but a bounded value is still the promise.
            }
        }
        let t = self.temperature * cfg.temperature_decay;
        self.temperature = if t > cfg.temperature_min { t } else { cfg.temperature_min };
        self.updates = self.updates.saturating_add(1);
    }
}

/// Arms per group of the softmax's running sums (see [`BanditState::sample`]).
pub const PREFIX_GROUP: usize = 3;

/// The largest element by a pairwise tree: `log2 K` compares deep instead of `K`. The
/// maximum of finite numbers and `-inf` does not depend on the order it is taken in.
#[inline]
fn max_tree<const K: usize>(z: &[f32; K]) -> f32 {
    let mut m = *z;
    let mut n = K;
    while n > 1 {
        let half = n.div_ceil(2);
        let (lo, hi) = m.split_at_mut(half);
        for (l, h) in lo.iter_mut().zip(hi.iter()).take(n / 2) {
            *l = if *h > *l { *h } else { *l };
        }
        n = half;
    }
    m.first().copied().unwrap_or(f32::NEG_INFINITY)
}

/// Running sums of non-negative weights, `PREFIX_GROUP` arms to a group: within a group
/// the sums run from the group's first weight, then every sum of group `g` gets the
/// total of groups `0 .. g` added once. The groups' sums do not wait on each other, so
/// the chain is `PREFIX_GROUP - 1 + groups - 1` additions instead of `K`.
///
/// The result never decreases along the arms (each step adds a non-negative number to
/// the same offset, and rounding is monotone), and an arm of weight zero repeats the
/// sum before it exactly, which is what the draw relies on.
#[inline]
fn grouped_prefix<const K: usize>(w: &[f32; K]) -> [f32; K] {
    let mut p = *w;
    for group in p.chunks_mut(PREFIX_GROUP) {
        let mut run = 0.0f32;
        for (i, x) in group.iter_mut().enumerate() {
            run = if i == 0 { *x } else { run + *x };
            *x = run;
        }
    }
    let mut offset = 0.0f32;
    for (g, group) in p.chunks_mut(PREFIX_GROUP).enumerate() {
        let group_total = group.last().copied().unwrap_or(0.0);
        if g > 0 {
            for x in group.iter_mut() {
                *x += offset;
            }
            offset += group_total;
        } else {
            // Not `0.0 + total`: the compiler must keep that addition (it is not exact
            // for -0.0), and it would sit on the chain the grouping exists to shorten.
            offset = group_total;
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_arms_layout() {
        let c = BanditConfig::standard();
        assert_eq!(c.arms[0], Arm { shield: 0, gain: 0.35 });
        assert_eq!(c.arms[5], Arm { shield: 1, gain: 1.0 });
        assert_eq!(c.arms[7], Arm { shield: 2, gain: 0.65 });
        assert_eq!(c.theta0[4], [0.0, 2.0, 0.0]);
        assert!(c.validate(3, 64).is_ok());
        assert!(c.validate(2, 64).is_err(), "arm indexes a missing shield");
        assert!(c.validate(3, 8).is_err(), "horizon longer than the ring");
    }

    #[test]
    fn scores_hand_computed() {
        let s = BanditState::new(&BanditConfig::standard());
        let z = s.scores(&[0.1, 0.5, 0.2]);
        assert_eq!(z[0], 0.2);
        assert_eq!(z[4], 1.0);
        assert!((z[8] - 0.4).abs() < 1e-7);
    }

    #[test]
    fn sampling_follows_the_softmax() {
        let cfg = BanditConfig::standard();
        let mut s = BanditState::new(&cfg);
        let z = s.scores(&[0.0, 1.0, 0.0]); // brake arms score 2, others 0
        let mut counts = [0u32; 9];
        let n = 20_000;
        for _ in 0..n {
            counts[s.sample(&z).arm as usize] += 1;
        }
        // p(brake arm) = e^2 / (3 e^2 + 6) for each of the three
        let p = libm::expf(2.0) / (3.0 * libm::expf(2.0) + 6.0); // libm: the oracle
        for (k, &count) in counts.iter().enumerate().take(6).skip(3) {
            let f = count as f32 / n as f32;
            assert!((f - p).abs() < 0.015, "arm {k}: {f} vs {p}");
        }
    }

    #[test]
    fn u_is_below_every_total() {
        // The largest draw times every float total in [1, 256) (nine arms' weights of at
        // most 1 each sum to less than that), exhaustively: below the total every time.
        // Smaller draws give no larger products (rounding is monotone).
        let r = ((u32::MAX >> 8) as f32) * (1.0 / 16_777_216.0);
        assert_eq!(r, 1.0 - 1.0 / 16_777_216.0);
        let (lo, hi) = (1.0f32.to_bits(), 256.0f32.to_bits());
        let mut bad = None;
        for bits in lo..hi {
            let total = f32::from_bits(bits);
            if !(r * total < total) {
                bad = Some(total);
                break;
            }
        }
        assert_eq!(bad, None);
    }

    #[test]
    fn select_is_sample_of_scores() {
        let cfg = BanditConfig::standard();
        let (mut a, mut b) = (BanditState::new(&cfg), BanditState::new(&cfg));
        for t in 0..500 {
            let c = [(t % 7) as f32 / 6.0, (t % 11) as f32 / 10.0, (t % 5) as f32 / 4.0];
            let z = b.scores(&c);
            let mut got = [f32::NAN; 9];
            assert_eq!(a.select(&c, &mut got), b.sample(&z), "tick {t}");
            assert_eq!(got, z);
            assert_eq!(a, b);
        }
    }

    #[test]
    fn grouped_prefix_hand_computed_and_monotone() {
        let w = [1.0f32, 2.0, 3.0, 0.0, 4.0, 5.0, 6.0, 0.0, 0.0];
        assert_eq!(grouped_prefix(&w), [1.0, 3.0, 6.0, 6.0, 10.0, 15.0, 21.0, 21.0, 21.0]);
        // Weights of very different sizes: never decreasing, zero weights repeat exactly.
        let w: [f32; 9] = core::array::from_fn(|k| if k % 4 == 1 { 0.0 } else { libm::expf(-3.7 * k as f32) * 1e3 });
        let p = grouped_prefix(&w);
        for k in 1..9 {
            assert!(p[k] >= p[k - 1], "{p:?}");
            if w[k] == 0.0 {
                assert_eq!(p[k].to_bits(), p[k - 1].to_bits());
            }
        }
        let sum: f64 = w.iter().map(|x| *x as f64).sum();
        assert!((p[8] as f64 - sum).abs() < 1e-4 * sum);
    }

    #[test]
    fn max_tree_is_the_maximum() {
        assert_eq!(max_tree(&[0.5f32, -1.0, 3.0, 2.0, 3.0, f32::NEG_INFINITY, 0.0, 1.0, 2.9]), 3.0);
        assert_eq!(max_tree(&[f32::NEG_INFINITY; 9]), f32::NEG_INFINITY);
        assert_eq!(max_tree(&[7.0f32]), 7.0);
        for k in 0..9 {
            let mut z = [0.0f32; 9];
            z[k] = 1.0;
            assert_eq!(max_tree(&z), 1.0, "max at {k}");
        }
    }

    #[test]
    fn non_finite_scores_get_no_weight() {
        let cfg = BanditConfig::standard();
        let mut s = BanditState::new(&cfg);
        let mut z = [0.0f32; 9];
        z[2] = f32::NAN;
        z[5] = f32::INFINITY;
        for _ in 0..2_000 {
            let a = s.sample(&z).arm;
            assert!(a != 2 && a != 5, "drew a non-finite arm");
        }
        let sel = s.sample(&[f32::NAN; 9]);
        assert_eq!(sel, Selection { arm: 0, probability: 1.0 / 9.0 });
    }

    #[test]
    fn update_is_local_bounded_and_anneals() {
        let cfg = BanditConfig::standard();
        let mut s = BanditState::new(&cfg);
        let before = s.theta();
        s.update(&cfg, 4, &[0.2, 1.0, 0.0], 1.0);
        // step = 0.1 * (1 - 0.5) = 0.05
        assert!((s.theta()[4][0] - 0.01).abs() < 1e-7);
        assert!((s.theta()[4][1] - 2.05).abs() < 1e-6);
        for k in (0..9).filter(|k| *k != 4) {
            assert_eq!(s.theta()[k], before[k]);
        }
        assert!((s.temperature() - 0.999).abs() < 1e-7);
        for _ in 0..100_000 {
            s.update(&cfg, 4, &[1.0, 1.0, 1.0], 1.0);
        }
        assert!(s.theta()[4].iter().all(|t| t.abs() <= cfg.theta_max));
        assert_eq!(s.temperature(), cfg.temperature_min);
    }
}
