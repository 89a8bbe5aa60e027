//! gymnasium's `Pendulum-v1`, to check SAC on a standard task before trusting it on
//! driving.
//!
//! Dynamics, reward and limits are gymnasium's (`gymnasium/envs/classic_control/pendulum.py`):
//! `g = 10`, `m = 1`, `l = 1`, `dt = 0.05`, `|thdot| <= 8`, `|u| <= 2`,
//! `thdot' = thdot + (3 g / (2 l) sin(th) + 3 / (m l^2) u) dt` (then clipped),
//! `th' = th + thdot' dt`, reward `-(norm(th)^2 + 0.1 thdot^2 + 0.001 u^2)` computed from
//! the state *before* the step, observation `[cos th, sin th, thdot]`, start
//! `th ~ U[-pi, pi]`, `thdot ~ U[-1, 1]`, never terminal, truncated after 200 steps
//! (gymnasium's `TimeLimit`). The state is integrated in f64 as numpy does.
//!
//! The action is the normalised torque in `[-1, 1]`, scaled by 2 (what SB3 does with
//! Pendulum's `Box(-2, 2)` action space); values outside are clipped.

use rail_sim::{Env, StepOutcome};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Gravity (m/s^2).
pub const G: f64 = 10.0;
/// Pole mass.
pub const M: f64 = 1.0;
/// Pole length.
pub const L: f64 = 1.0;
/// Time step (s).
pub const DT: f64 = 0.05;
/// Angular speed limit (rad/s).
pub const MAX_SPEED: f64 = 8.0;
/// Torque limit.
pub const MAX_TORQUE: f64 = 2.0;
/// Steps per episode (gymnasium's registered time limit).
pub const MAX_STEPS: u32 = 200;

/// The Pendulum-v1 environment.
#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    th: f64,
    thdot: f64,
    t: u32,
}

impl Pendulum {
    /// A pendulum hanging at rest; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        Self::default()
    }

    /// Current `(theta, theta_dot)`.
    pub fn state(&self) -> (f64, f64) {
        (self.th, self.thdot)
    }

    /// Put the pendulum in a given state (for tests and demos).
    pub fn set_state(&mut self, th: f64, thdot: f64) {
        self.th = th;
        self.thdot = thdot;
        self.t = 0;
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.th.cos() as f32;
        obs[1] = self.th.sin() as f32;
        obs[2] = self.thdot as f32;
    }
}

/// Angle wrapped into `[-pi, pi)`, as gymnasium's `angle_normalize`.
pub fn angle_normalize(x: f64) -> f64 {
    use core::f64::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Env for Pendulum {
    type Info = ();

    fn obs_dim(&self) -> usize {
        3
    }

    fn act_dim(&self) -> usize {
        1
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.th = rng.random_range(-core::f64::consts::PI..=core::f64::consts::PI);
        self.thdot = rng.random_range(-1.0..=1.0);
        self.t = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepOutcome<()> {
        // A non-finite torque is treated as no torque rather than poisoning the state.
        let a = action[0] as f64;
        let u = if a.is_finite() { (a * MAX_TORQUE).clamp(-MAX_TORQUE, MAX_TORQUE) } else { 0.0 };
        let (th, thdot) = (self.th, self.thdot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let newthdot =
            (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT).clamp(-MAX_SPEED, MAX_SPEED);
        self.th = th + newthdot * DT;
        self.thdot = newthdot;
        self.t += 1;
        self.write_obs(obs);
        StepOutcome { reward: -cost as f32, cost: 0.0, terminated: false, truncated: self.t >= MAX_STEPS, info: () }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_matches_hand_computation() {
        let mut p = Pendulum::new();
        p.set_state(0.5, -1.0);
        let mut obs = [0.0f32; 3];
        let out = p.step(&[0.25], &mut obs);
        // u = 0.5; cost = 0.25 + 0.1 + 0.001 * 0.25
        assert!((out.reward as f64 + 0.350_25).abs() < 1e-6);
        let thdot = -1.0 + (15.0 * 0.5f64.sin() + 3.0 * 0.5) * 0.05;
        let th = 0.5 + thdot * 0.05;
        assert!((p.state().0 - th).abs() < 1e-12 && (p.state().1 - thdot).abs() < 1e-12);
        assert_eq!(obs, [th.cos() as f32, th.sin() as f32, thdot as f32]);
        assert!(!out.terminated && !out.truncated);
    }

    #[test]
    fn limits_and_time_limit() {
        let mut p = Pendulum::new();
        p.set_state(3.0, 7.9);
        let mut obs = [0.0f32; 3];
        // Torque clipped to 2, speed clipped to 8.
        let out = p.step(&[5.0], &mut obs);
        assert_eq!(p.state().1, MAX_SPEED);
        let cost = angle_normalize(3.0).powi(2) + 0.1 * 7.9 * 7.9 + 0.001 * 4.0;
        assert!((out.reward as f64 + cost).abs() < 1e-5);
        p.step(&[f32::NAN], &mut obs);
        assert!(p.state().0.is_finite());
        let mut n = 2;
        while !p.step(&[0.0], &mut obs).truncated {
            n += 1;
        }
        assert_eq!(n + 1, MAX_STEPS as usize);
    }

    #[test]
    fn reset_is_seeded_and_in_range() {
        let (mut a, mut b) = (Pendulum::new(), Pendulum::new());
        let (mut oa, mut ob) = ([0.0f32; 3], [0.0f32; 3]);
        a.reset(11, &mut oa);
        b.reset(11, &mut ob);
        assert_eq!(oa, ob);
        for s in 0..100 {
            a.reset(s, &mut oa);
            let (th, thdot) = a.state();
            assert!(th.abs() <= core::f64::consts::PI && thdot.abs() <= 1.0);
        }
    }

    #[test]
    fn angle_normalize_wraps() {
        assert!((angle_normalize(3.0 * core::f64::consts::PI) + core::f64::consts::PI).abs() < 1e-12);
        assert!((angle_normalize(-0.5) + 0.5).abs() < 1e-12);
    }
}
