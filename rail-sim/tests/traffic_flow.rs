//! Dense traffic on every block type keeps flowing: no vehicle stands still for long
//! unless what it waits for stands too (a standing leader, the ego or an object).

use rail_sim::map::BLOCK_KINDS;
use rail_sim::traffic::Occ;
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

/// Longest a vehicle may stand with nothing standing in front of it, steps (20 s). Queues
/// restarting take a few seconds; what takes longest is a ring entry waiting for a gap
/// (bounded by the impatience rule: after 10 s the critical gap is down to 2 s).
const MAX_WAIT: u32 = 200;
/// Standing, m/s.
const STILL: f64 = 0.05;

/// A map of `kind` blocks only with dense traffic and no objects.
fn dense(kind: usize) -> SimConfig {
    let mut w = [0.0; 8];
    w[kind] = 1.0;
    SimConfig { map_blocks: 3, block_weights: w, traffic_density: 0.3, accident_prob: 0.0, ..SimConfig::default() }
}

/// Steps each vehicle of a run of `seed` stood without a standing leader, at most; with
/// the vehicle, lane and step where that happened.
fn longest_unexplained_wait(cfg: SimConfig, seed: u64, steps: u32) -> (u32, String) {
    let mut env = DrivingEnv::new(cfg).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    env.reset(seed, &mut obs);
    let mut wait = vec![0u32; env.traffic().len()];
    let mut worst = (0, String::new());
    for _ in 0..steps {
        // The ego parks at its spawn point (a standing obstacle traffic must pass or
        // queue behind); traffic alone has to keep flowing.
        let out = env.step(&[0.0, -1.0], &mut obs);
        if out.done() {
            break;
        }
        let map = env.map();
        let index = env.lane_index();
        for (i, t) in env.traffic().iter().enumerate() {
            if !t.active || t.dormant || t.speed > STILL {
                wait[i] = 0;
                continue;
            }
            let mut hop = 0;
            let lead = index.leader(map, t.lane, t.s, Occ::Traffic(i as u16), 120.0, |l| {
                hop += 1;
                if hop == 1 && l == t.lane {
                    t.next
                } else {
                    map.lane(l).successors.first().copied()
                }
            });
            let explained = lead.is_some_and(|n| {
                n.speed <= 0.5
                    || match n.who {
                        Some(Occ::Traffic(j)) => env.traffic()[j as usize].dormant,
                        _ => false,
                    }
            });
            wait[i] = if explained { 0 } else { wait[i] + 1 };
            if wait[i] > worst.0 {
                worst = (
                    wait[i],
                    format!(
                        "vehicle {i} on lane {} ({:?}) s {:.1}, step {}, leader {:?}",
                        t.lane,
                        map.lane(t.lane).kind,
                        t.s,
                        env.steps(),
                        lead
                    ),
                );
            }
        }
    }
    worst
}

#[test]
fn dense_traffic_never_waits_for_nothing_on_any_block_type() {
    for (k, kind) in BLOCK_KINDS.iter().enumerate() {
        for seed in 0..3u64 {
            let (w, at) = longest_unexplained_wait(dense(k), seed, 600);
            assert!(w <= MAX_WAIT, "{kind:?} seed {seed}: stood {w} steps with nothing standing ahead: {at}");
        }
    }
}
