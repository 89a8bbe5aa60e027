//! The offline runner: any [`OffPolicy`] learner updated from batches of a fixed
//! [`Dataset`] (no environment steps): offline RL and imitation.

use crate::algo::{OffPolicy, UpdateStats};
use crate::buffer::{Batch, Dataset, DatasetError};
use crate::rng::rng_for;
use serde::{Deserialize, Serialize};

/// Settings of the offline loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OfflineConfig {
    /// Gradient updates.
    pub updates: u64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Seed of the batch sampling.
    pub seed: u64,
}

impl Default for OfflineConfig {
    fn default() -> Self {
        Self { updates: 10_000, batch_size: 256, seed: 0 }
    }
}

const STREAM_SAMPLE: u64 = 31;

/// `cfg.updates` updates of `algo` on uniformly sampled batches of `data`; `on_update`
/// sees each update's number (from 1) and statistics.
pub fn train<A: OffPolicy>(
    algo: &mut A,
    data: &Dataset,
    cfg: &OfflineConfig,
    mut on_update: impl FnMut(u64, &A::Stats),
) -> Result<Vec<(String, f32)>, DatasetError> {
    let mut rng = rng_for(cfg.seed, STREAM_SAMPLE);
    let mut batch = Batch::with_capacity(cfg.batch_size, data.obs_dim(), data.act_dim());
    let mut last = Vec::new();
    for k in 1..=cfg.updates {
        data.sample(cfg.batch_size, &mut batch, &mut rng)?;
        let stats = algo.update(&batch);
        on_update(k, &stats);
        if k == cfg.updates {
            last = stats.scalars().into_iter().map(|(n, v)| (n.to_string(), v)).collect();
        }
    }
    Ok(last)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::{BehaviourCloning, Sac, SacConfig};
    use crate::buffer::dataset::DatasetRow;
    use crate::rng::rng_for;
    use rand::Rng;

    /// The known policy the dataset demonstrates.
    fn expert(s: &[f32]) -> [f32; 2] {
        [0.6 * s[0], -0.4 * s[1]]
    }

    fn dataset(n: usize) -> Dataset {
        let mut r = rng_for(4, 0);
        let mut d = Dataset::new(3, 2);
        for _ in 0..n {
            let s: Vec<f32> = (0..3).map(|_| r.random_range(-1.0..1.0)).collect();
            d.push(DatasetRow {
                action: expert(&s).to_vec(),
                agent_action: None,
                reward: 0.0,
                cost: 0.0,
                next_obs: s.clone(),
                obs: s,
                terminated: true,
                truncated: false,
                takeover: true,
            })
            .unwrap();
        }
        d
    }

    #[test]
    fn behaviour_cloning_from_a_dataset_recovers_the_demonstrated_policy() {
        let d = dataset(256);
        let mut sac =
            Sac::new(SacConfig { obs_dim: 3, act_dim: 2, hidden: vec![32, 32], seed: 1, ..SacConfig::default() })
                .unwrap();
        sac.add_actor_loss(Box::new(BehaviourCloning::new(10.0).unwrap()));
        let gap = |sac: &mut Sac| {
            let (mut err, mut rng, mut a) = (0.0f32, rng_for(0, 0), [0.0f32; 2]);
            for row in d.rows() {
                sac.act(&row.obs, true, &mut rng, &mut a);
                let e = expert(&row.obs);
                err += (a[0] - e[0]).powi(2) + (a[1] - e[1]).powi(2);
            }
            err / d.len() as f32
        };
        let before = gap(&mut sac);
        let mut seen = 0;
        let cfg = OfflineConfig { updates: 400, batch_size: 64, seed: 2 };
        let last = train(&mut sac, &d, &cfg, |k, _| seen = k).unwrap();
        let after = gap(&mut sac);
        assert_eq!(seen, 400);
        assert!(after < 0.1 * before, "BC gap {after} vs {before}");
        assert!(last.iter().any(|(n, _)| n == "bc_loss"), "{last:?}");
        assert!(matches!(train(&mut sac, &Dataset::new(3, 2), &cfg, |_, _| {}), Err(DatasetError::Empty)));
    }
}
