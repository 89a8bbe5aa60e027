//! Diagnostic: drive the test scenes with a run's actor alone (no human, no safety
//! layer) in the run's own world, and say how and where each episode ends and how far
//! the actor is from the expert.
//!
//! `cargo run --release -p rail-train --example alone_probe -- RUN_DIR [STEP] [SCENES]`
//!
//! STEP picks `checkpoints/step-STEP` (default: the latest); SCENES the number of test
//! scenes (default 50). `TRACE=k` prints every tick of test episode k (with `SENS=1`, also
//! the five observation entries the actor's accel changes most with).

use std::collections::BTreeMap;

use rail_core::Action;
use rail_sim::{DrivingEnv, Env, Scenes};
use rail_train::eval::GreedyActor;
use rail_train::run_dir::RunDir;

fn main() {
    let mut args = std::env::args().skip(1);
    let run = RunDir::open(args.next().expect("usage: alone_probe RUN_DIR [STEP] [SCENES]")).unwrap();
    let ck = match args.next().filter(|s| s != "latest") {
        Some(step) => run.path().join("checkpoints").join(format!("step-{step}")),
        None => run.latest_checkpoint().unwrap().expect("the run has no checkpoint"),
    };
    let scenes: u64 = args.next().map_or(50, |s| s.parse().expect("SCENES is a number"));
    let cfg = run.read_config().unwrap();
    let sac = RunDir::load_learner::<rail_train::algo::Sac>(&ck).unwrap();
    let mut pi = GreedyActor::new(sac.policy_net());
    let mut env = DrivingEnv::new(cfg.sim.clone()).unwrap();
    let mut obs = vec![0.0f32; cfg.sim.obs_dim()];
    let trace: Option<u64> = std::env::var("TRACE").ok().and_then(|s| s.parse().ok());
    let sens = std::env::var_os("SENS").is_some();
    // (end, block kind, lane kind) -> count
    let mut ends: BTreeMap<(String, String, String), u32> = BTreeMap::new();
    let (mut ds, mut da, mut n) = (0.0f64, 0.0f64, 0u64);
    for i in 0..scenes {
        env.reset(Scenes::test().seed(i), &mut obs);
        loop {
            let a = pi.act(&obs);
            let e = env.expert_action();
            if sens && trace == Some(i) {
                // Finite-difference gains of the actor's accel on each observation entry:
                // which inputs it swings with.
                let mut g: Vec<(f32, usize, f32)> = (0..obs.len())
                    .map(|j| {
                        let mut o2 = obs.clone();
                        o2[j] += 0.05;
                        let b = pi.act(&o2);
                        let (da, ds) = ((b.accel - a.accel) / 0.05, (b.steer - a.steer) / 0.05);
                        let _ = ds;
                        (da.abs(), j, da)
                    })
                    .collect();
                g.sort_by(|x, y| y.0.total_cmp(&x.0));
                println!("  gains {:?}", g.iter().take(5).map(|x| (x.1, x.2)).collect::<Vec<_>>());
            }
            if trace == Some(i) {
                let loc = env.ego_location();
                let lane = env.map().lane(loc.lane);
                let cmd = &obs[obs.len() - 3..];
                // The nearest active traffic vehicle, in the ego's frame.
                let pose = env.ego().pose;
                let near = env
                    .traffic()
                    .iter()
                    .filter(|v| v.active)
                    .map(|v| (pose.to_local(v.obb().center), v.speed))
                    .min_by(|a, b| a.0.norm2().total_cmp(&b.0.norm2()));
                let near = near.map_or(String::new(), |(q, v)| format!(" car ({:+.1},{:+.1}) v {v:.1}", q.x, q.y));
                println!(
                    "t{} lane {} {:?}/{:?} s {:.1}/{:.1} l {:+.2} v {:.1} cmd {:?} actor ({:+.2},{:+.2}) expert ({:+.2},{:+.2}){near}",
                    env.steps(),
                    loc.lane,
                    env.map().blocks[lane.block as usize].kind,
                    lane.kind,
                    loc.s,
                    lane.length(),
                    loc.l,
                    env.ego().speed,
                    cmd,
                    a.steer,
                    a.accel,
                    e.steer,
                    e.accel
                );
            }
            ds += ((a.steer - e.steer) as f64).abs();
            da += ((a.accel - e.accel) as f64).abs();
            n += 1;
            let out = env.step_action(Action::new(a.steer, a.accel), Some(&mut obs));
            if out.done() {
                let end = out.info.end_name();
                let loc = env.ego_location();
                let lane = env.map().lane(loc.lane);
                let block = format!("{:?}", env.map().blocks[lane.block as usize].kind);
                println!(
                    "scene {i}: {end} at t{} in {block}/{:?} s {:.1}/{:.1} l {:+.2} v {:.1} rc {:.2}",
                    out.info.step,
                    lane.kind,
                    loc.s,
                    lane.length(),
                    loc.l,
                    out.info.speed,
                    out.info.route_completion
                );
                *ends.entry((end.to_string(), block, format!("{:?}", lane.kind))).or_default() += 1;
                break;
            }
        }
    }
    for ((end, block, lane), c) in &ends {
        println!("{c:3} {end} {block} {lane}");
    }
    println!("mean |steer - expert| {:.3} |accel - expert| {:.3}", ds / n as f64, da / n as f64);
}
