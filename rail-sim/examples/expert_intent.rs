//! How steady the expert's lane decisions are: drive the expert through scenes and
//! count, per tick, its lane intent ([`rail_sim::LaneIntent`]): how many ticks it wants
//! to change lanes, how many change decisions it starts, how many of them it gives up
//! before the ego reaches another lane, and how long a decision lasts. A decision that
//! flickers on and off is one an imitator cannot fit from the states.
//!
//! `cargo run --release -p rail-sim --example expert_intent -- [train|test] [scenes] [default|haco]`

use rail_sim::{DrivingEnv, Env, LaneIntent, Scenes, SimConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let split = args.get(1).map_or("train", String::as_str);
    let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let cfg = match args.get(3).map_or("haco", String::as_str) {
        "default" => SimConfig::default(),
        _ => SimConfig::haco(),
    };
    let scenes = match split {
        "test" => Scenes::test(),
        _ => Scenes::train(),
    };
    let mut env = DrivingEnv::new(cfg.clone()).unwrap();
    let mut obs = vec![0.0f32; cfg.obs_dim()];
    let expert = rail_sim::Expert::default();
    let (mut ticks, mut changing, mut started, mut abandoned, mut short) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut lengths: Vec<u32> = Vec::new();
    for k in 0..n {
        env.reset(scenes.seed(k), &mut obs);
        let mut prev = LaneIntent::Keep;
        let mut run = 0u32;
        let mut lane_at_start = env.ego_location().lane;
        loop {
            let intent = expert.intent(&env);
            let lane = env.ego_location().lane;
            ticks += 1;
            if intent != LaneIntent::Keep {
                changing += 1;
            }
            if intent != prev {
                if prev != LaneIntent::Keep {
                    // A decision ends: did the ego get onto another lane while it held?
                    lengths.push(run);
                    if run < 5 {
                        short += 1;
                    }
                    if lane == lane_at_start {
                        abandoned += 1;
                    }
                }
                if intent != LaneIntent::Keep {
                    started += 1;
                    lane_at_start = lane;
                }
                run = 0;
            }
            run += 1;
            prev = intent;
            let a = expert.act(&env);
            if env.step_action(a, Some(&mut obs)).done() {
                break;
            }
        }
    }
    lengths.sort_unstable();
    let q = |p: f64| lengths.get(((lengths.len() as f64 - 1.0) * p) as usize).copied().unwrap_or(0);
    println!(
        "{split} {n} scenes: {ticks} ticks, changing {changing} ({:.1} %); decisions started {started}, \
         given up before another lane {abandoned}, shorter than 5 ticks {short}; length median {} p10 {} p90 {}",
        100.0 * changing as f64 / ticks as f64,
        q(0.5),
        q(0.1),
        q(0.9)
    );
}
