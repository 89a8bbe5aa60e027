//! The environment interface training and evaluation are written against.

/// What one [`Env::step`] returns besides the next observation.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutcome<I> {
    /// Reward of this transition.
    pub reward: f32,
    /// Safety cost of this transition (1 per crash / out-of-road step in the driving env).
    pub cost: f32,
    /// The episode ended in a terminal state (success, crash, out of road...).
    pub terminated: bool,
    /// The episode was cut off without reaching a terminal state (time limit).
    pub truncated: bool,
    /// Environment-specific diagnostics.
    pub info: I,
}

impl<I> StepOutcome<I> {
    /// The episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A reinforcement-learning environment with continuous actions in `[-1, 1]^act_dim`.
///
/// Observations are written into caller-owned buffers so a step allocates nothing.
pub trait Env {
    /// Environment-specific per-step diagnostics.
    type Info: Clone + core::fmt::Debug;

    /// Length of the observation vector.
    fn obs_dim(&self) -> usize;
    /// Length of the action vector; every component lives in `[-1, 1]`.
    fn act_dim(&self) -> usize;
    /// Start a new episode from `seed` and write the first observation into `obs`
    /// (`obs.len() == obs_dim()`). The same seed gives the same episode.
    fn reset(&mut self, seed: u64, obs: &mut [f32]);
    /// Apply `action` (`action.len() == act_dim()`), advance one control step and write
    /// the next observation into `obs`.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepOutcome<Self::Info>;
}
