//! Episodes outside training: the seeds of training and evaluation episodes, and the
//! deterministic evaluation of a [`Policy`] on any [`Env`].
//!
//! Episode `e` of training resets the env with `episode_seed(seed, e)`, evaluation
//! episode `e` with `episode_seed(seed ^ EVAL_SALT, e)`, so training and evaluation never
//! share start states.

use crate::policy::Policy;
use crate::rng::rng_for;
use rail_sim::Env;

/// Salt separating evaluation episode seeds from training ones.
pub const EVAL_SALT: u64 = 0x5eed_e7a1;

/// Seed of episode `e` of a run seeded `seed` (SplitMix64 of the pair).
pub fn episode_seed(seed: u64, e: u64) -> u64 {
    let mut z = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(e).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Returns of `episodes` evaluation episodes with the policy's deterministic action.
pub fn evaluate<E: Env, P: Policy>(env: &mut E, policy: &mut P, episodes: u64, seed: u64) -> Vec<f32> {
    let mut rng = rng_for(seed, 0); // unused by deterministic actions, required by `act`
    evaluate_with(env, episodes, seed, |obs, a| policy.act(obs, true, &mut rng, a))
}

/// Returns of `episodes` evaluation episodes of an arbitrary policy `policy(obs, action)`.
pub fn evaluate_with<E: Env>(
    env: &mut E,
    episodes: u64,
    seed: u64,
    mut policy: impl FnMut(&[f32], &mut [f32]),
) -> Vec<f32> {
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let mut obs = vec![0.0f32; od];
    let mut next = vec![0.0f32; od];
    let mut action = vec![0.0f32; ad];
    (0..episodes)
        .map(|e| {
            env.reset(episode_seed(seed ^ EVAL_SALT, e), &mut obs);
            let mut ret = 0.0f32;
            loop {
                policy(&obs, &mut action);
                let out = env.step(&action, &mut next);
                ret += out.reward;
                core::mem::swap(&mut obs, &mut next);
                if out.done() {
                    break ret;
                }
            }
        })
        .collect()
}

/// Mean of a slice (0 for an empty one).
pub fn mean(xs: &[f32]) -> f32 {
    if xs.is_empty() {
        0.0
    } else {
        xs.iter().sum::<f32>() / xs.len() as f32
    }
}
