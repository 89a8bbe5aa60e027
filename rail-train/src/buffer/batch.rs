//! The one minibatch type every learner reads: columns of `(s, a_agent, u, r, c, s')`
//! plus the human-in-the-loop columns, row-major, reused across updates.

/// A minibatch of transitions, row-major, reused across updates.
///
/// `actions` is what the environment executed (the agent's action, the shield's blend or
/// the human's); `agent_actions` is what the agent proposed. Off-policy RL trains its
/// critics on `actions`; HACO-style learners also need `agent_actions` to charge a
/// takeover to the action that caused it. Without a human the two are equal.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Number of transitions.
    pub size: usize,
    /// `[size x obs_dim]` observations.
    pub obs: Vec<f32>,
    /// `[size x act_dim]` executed actions.
    pub actions: Vec<f32>,
    /// `[size x act_dim]` the agent's proposed actions.
    pub agent_actions: Vec<f32>,
    /// `[size]` rewards (what the run's reward function gave, e.g. the dual reward).
    pub rewards: Vec<f32>,
    /// `[size]` environment safety costs.
    pub costs: Vec<f32>,
    /// `[size x obs_dim]` next observations.
    pub next_obs: Vec<f32>,
    /// `[size]` 1.0 where the transition ended in a terminal state (not a time limit).
    pub terminated: Vec<f32>,
    /// `[size]` environment steps from `s` to the `s'` the row bootstraps from: 1, or up
    /// to `n` for an n-step replay ([`crate::buffer::NStep`]), whose `rewards` and costs
    /// are then the discounted sums over those steps. The learner discounts the
    /// bootstrap by `gamma^bootstrap_steps`.
    pub bootstrap_steps: Vec<f32>,
    /// `[size]` importance weights (all 1 for uniform replay).
    pub weights: Vec<f32>,
    /// `[size]` replay slots the transitions came from (for priority updates).
    pub indices: Vec<usize>,
    /// `[size]` 1.0 where the human drove (the executed action is a human
    /// demonstration), else 0.
    pub takeover: Vec<f32>,
    /// `[size]` 1.0 on the first step of a takeover, else 0.
    pub takeover_start: Vec<f32>,
    /// `[size]` the takeover cost charged on that step (HACO's; non-zero only on a
    /// takeover's first step).
    pub takeover_cost: Vec<f32>,
    /// The on-policy columns, filled by [`crate::buffer::RolloutBuffer::fill`] only.
    pub on_policy: OnPolicyColumns,
}

/// What an on-policy update reads besides the common columns, `[size]` each.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OnPolicyColumns {
    /// `log pi(a|s)` under the policy that acted.
    pub log_probs: Vec<f32>,
    /// `V(s)` when acting.
    pub values: Vec<f32>,
    /// `V_c(s)` when acting.
    pub cost_values: Vec<f32>,
    /// Reward advantages.
    pub advantages: Vec<f32>,
    /// Reward returns.
    pub returns: Vec<f32>,
    /// Cost advantages.
    pub cost_advantages: Vec<f32>,
    /// Cost returns.
    pub cost_returns: Vec<f32>,
}

impl OnPolicyColumns {
    /// Resize every column for `size` rows.
    pub fn resize(&mut self, size: usize) {
        for c in [
            &mut self.log_probs,
            &mut self.values,
            &mut self.cost_values,
            &mut self.advantages,
            &mut self.returns,
            &mut self.cost_advantages,
            &mut self.cost_returns,
        ] {
            c.resize(size, 0.0);
        }
    }
}

impl Batch {
    /// Buffers for `size` transitions of the given dimensions (weights set to 1).
    pub fn with_capacity(size: usize, obs_dim: usize, act_dim: usize) -> Self {
        let mut b = Self::default();
        b.resize(size, obs_dim, act_dim);
        b
    }

    /// Resize every buffer for `size` transitions.
    pub fn resize(&mut self, size: usize, obs_dim: usize, act_dim: usize) {
        self.size = size;
        self.obs.resize(size * obs_dim, 0.0);
        self.actions.resize(size * act_dim, 0.0);
        self.agent_actions.resize(size * act_dim, 0.0);
        self.rewards.resize(size, 0.0);
        self.costs.resize(size, 0.0);
        self.next_obs.resize(size * obs_dim, 0.0);
        self.terminated.resize(size, 0.0);
        self.bootstrap_steps.resize(size, 1.0);
        self.weights.resize(size, 1.0);
        self.indices.resize(size, 0);
        self.takeover.resize(size, 0.0);
        self.takeover_start.resize(size, 0.0);
        self.takeover_cost.resize(size, 0.0);
    }

    /// Rows where the human drove.
    pub fn human_rows(&self) -> usize {
        self.takeover.iter().take(self.size).filter(|&&d| d > 0.0).count()
    }
}
