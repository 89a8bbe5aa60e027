//! `Budget`: a constrained task with a known answer, for the Lagrangian learners.
//!
//! One constant observation, one action `a` (clipped to `[-1, 1]`), episodes of
//! `horizon` steps ended by a time limit; reward `a`, cost `(a + 1) / 2` per step. The
//! unconstrained optimum is `a = 1`, an episode cost of `horizon`; under a limit of
//! `horizon / 2` on the episode cost the constrained optimum is `a = 0`, whose episode
//! cost is exactly the limit, and the multiplier that balances it is 2 (reward slope 1
//! against cost slope 1/2).

use rail_sim::{Env, StepOutcome};

/// The task (module docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Budget {
    horizon: u32,
    t: u32,
}

impl Budget {
    /// Episodes of `horizon` steps (at least 1).
    pub fn new(horizon: u32) -> Self {
        Self { horizon: horizon.max(1), t: 0 }
    }
}

impl Env for Budget {
    type Info = ();

    fn obs_dim(&self) -> usize {
        1
    }

    fn act_dim(&self) -> usize {
        1
    }

    fn reset(&mut self, _seed: u64, obs: &mut [f32]) {
        self.t = 0;
        obs[0] = 1.0;
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepOutcome<()> {
        self.t += 1;
        obs[0] = 1.0;
        // A non-finite action is no action (cost 1/2, reward 0), not a poisoned return.
        let a = if action[0].is_finite() { action[0].clamp(-1.0, 1.0) } else { 0.0 };
        StepOutcome { reward: a, cost: (a + 1.0) / 2.0, terminated: false, truncated: self.t >= self.horizon, info: () }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rewards_costs_and_the_time_limit_by_hand() {
        let mut e = Budget::new(3);
        let mut o = [0.0f32];
        e.reset(0, &mut o);
        let steps: Vec<_> = [1.5, 0.0, -1.0].iter().map(|&a| e.step(&[a], &mut o)).collect();
        assert_eq!(steps.iter().map(|s| (s.reward, s.cost)).collect::<Vec<_>>(), [(1.0, 1.0), (0.0, 0.5), (-1.0, 0.0)]);
        assert_eq!(steps.iter().map(|s| s.truncated).collect::<Vec<_>>(), [false, false, true]);
        assert!(steps.iter().all(|s| !s.terminated) && o == [1.0]);
        assert_eq!(e.step(&[f32::NAN], &mut o).reward, 0.0);
    }
}
