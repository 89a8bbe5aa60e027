//! The privileged expert arrives without a crash on a fixed handful of test scenes, in the
//! default config and in the HACO preset (a floor; `expert_eval` measures whole splits).

use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

/// Scenes from the test split: seven of them are scenes the expert failed on before
/// dormant traffic was woken ahead of awake traffic (stalls behind dormant queues at
/// roundabouts and in-ramps, two crashes), plus 1000. 1003 (the ego stops nose-on to a
/// broken-down car it cannot steer around from a standstill) and 1087 (a slow ring
/// entry) still fail in the default config.
const SEEDS: [u64; 8] = [1000, 1003, 1015, 1030, 1033, 1048, 1051, 1087];

fn arrivals(cfg: SimConfig) -> (usize, Vec<u64>) {
    let mut env = DrivingEnv::new(cfg).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    let mut failed = Vec::new();
    for seed in SEEDS {
        env.reset(seed, &mut obs);
        loop {
            let a = env.expert_action();
            let out = env.step(&[a.steer, a.accel], &mut obs);
            if out.done() {
                if !out.info.success {
                    failed.push(seed);
                }
                break;
            }
        }
    }
    (SEEDS.len() - failed.len(), failed)
}

#[test]
fn expert_arrives_on_the_fixed_scenes_in_both_presets() {
    for (name, cfg) in [("default", SimConfig::default()), ("haco", SimConfig::haco())] {
        let (ok, failed) = arrivals(cfg);
        assert!(ok >= 6, "{name}: {ok}/{} arrivals, failed {failed:?}", SEEDS.len());
    }
}
