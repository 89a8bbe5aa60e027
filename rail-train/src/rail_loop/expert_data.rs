//! Recorded demonstrations: the privileged expert driving a run's world, as an offline
//! [`Dataset`] for the offline and imitation learners (`rail dataset record`).
//!
//! Episode `k` is training scene `k` ([`train_scene`]); the expert drives every tick,
//! its action optionally perturbed by the simulated human's noise model (each channel
//! drawn from a Gaussian around the expert's action with the human's documented
//! [`rail_sim::human::ExpertPolicyConfig`] deviations, clipped to `[-1, 1]`), and every
//! row is flagged as a demonstration. Recording stops after `steps` rows; the last row of
//! an episode cut there is marked truncated, so every episode boundary is explicit.

use super::{train_scene, LoopConfig, LoopError};
use crate::buffer::dataset::{Dataset, DatasetRow};
use crate::rng::rng_for;
use rail_sim::{DrivingEnv, Env};
use rand::Rng;
use rand_distr::StandardNormal;

const STREAM_NOISE: u64 = 61;

/// What a recording drove.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Rows (environment steps).
    pub rows: u64,
    /// Episodes begun.
    pub episodes: u64,
    /// Episodes that reached the goal.
    pub successes: u64,
    /// Rows with a safety cost (collision or off road).
    pub violations: u64,
}

/// `steps` rows of the expert driving `cfg`'s world, with the human's noise when `noisy`
/// (seeded by `seed`).
pub fn record_expert(
    cfg: &LoopConfig,
    steps: u64,
    noisy: bool,
    seed: u64,
) -> Result<(Dataset, RecordStats), LoopError> {
    cfg.sim.validate()?;
    cfg.human.validate().map_err(|e| LoopError::Human(e.to_string()))?;
    let std = [cfg.human.expert_policy.steer_std, cfg.human.expert_policy.accel_std];
    let mut env = DrivingEnv::new(cfg.sim.clone())?;
    let od = cfg.sim.obs_dim();
    let mut data = Dataset::new(od, 2);
    let (mut obs, mut next) = (vec![0.0f32; od], vec![0.0f32; od]);
    let mut rng = rng_for(seed, STREAM_NOISE);
    let mut stats = RecordStats::default();
    while stats.rows < steps {
        env.reset(train_scene(stats.episodes), &mut obs);
        stats.episodes += 1;
        loop {
            let e = env.expert_action();
            let mut a = [e.steer, e.accel];
            if noisy {
                for (x, s) in a.iter_mut().zip(std) {
                    let n: f32 = rng.sample(StandardNormal);
                    *x = (*x + s * n).clamp(-1.0, 1.0);
                }
            }
            let out = env.step(&a, &mut next);
            stats.rows += 1;
            stats.violations += u64::from(out.cost > 0.0);
            stats.successes += u64::from(out.info.success);
            let cut = stats.rows >= steps && !out.done();
            data.push(DatasetRow {
                obs: obs.clone(),
                action: a.to_vec(),
                agent_action: None,
                reward: out.reward,
                cost: out.cost,
                next_obs: next.clone(),
                terminated: out.terminated,
                truncated: out.truncated || cut,
                takeover: true,
            })
            .expect("rows of the world's own shape");
            core::mem::swap(&mut obs, &mut next);
            if out.done() || cut {
                break;
            }
        }
    }
    Ok((data, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_is_the_experts_drive_with_explicit_episode_ends() {
        let cfg =
            LoopConfig { sim: rail_sim::SimConfig { horizon: 60, ..LoopConfig::rail().sim }, ..LoopConfig::rail() };
        let (d, s) = record_expert(&cfg, 150, false, 0).unwrap();
        assert_eq!((d.len(), s.rows, s.episodes), (150, 150, 3), "60-step episodes: 60 + 60 + 30");
        let ends: Vec<usize> = (0..d.len()).filter(|&i| d.rows()[i].terminated || d.rows()[i].truncated).collect();
        assert_eq!(ends, vec![59, 119, 149]);
        assert!(d.rows().iter().all(|r| r.takeover && r.obs.len() == cfg.sim.obs_dim()));
        // The rows chain: each row's next observation is the next row's observation
        // inside an episode.
        assert!((0..149).filter(|i| !ends.contains(i)).all(|i| d.rows()[i].next_obs == d.rows()[i + 1].obs));
        // Without noise the actions are the expert's; with it they differ, repeatably.
        let (a, _) = record_expert(&cfg, 150, false, 0).unwrap();
        assert_eq!(a, d);
        let (n1, _) = record_expert(&cfg, 150, true, 3).unwrap();
        let (n2, _) = record_expert(&cfg, 150, true, 3).unwrap();
        assert_eq!(n1, n2);
        assert_ne!(n1.rows()[0].action, d.rows()[0].action);
    }
}
