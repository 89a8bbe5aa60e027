//! Drive the privileged expert over a scene split and print its success rate.
//!
//! `cargo run --release -p rail-sim --example expert_eval -- [test|train|validation] [density|haco]`
//! (`haco`: `SimConfig::haco()`, density 0.06 and the ego capped at 40 km/h). `SLOW=p`
//! sets the share of slow movers (`SimConfig::slow_mover_prob`). `TRACE=seed` prints every
//! 10th tick of that scene (the ego, its nearest traffic) and every 100th the standing
//! traffic vehicles.

use rail_sim::math::V2;
use rail_sim::{DrivingEnv, Env, Scenes, SimConfig, OBS_DIM};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let split = match args.get(1).map(String::as_str) {
        Some("train") => Scenes::train(),
        Some("validation") => Scenes::validation(),
        _ => Scenes::test(),
    };
    let mut cfg = SimConfig::default();
    match args.get(2).map(String::as_str) {
        Some("haco") => cfg = SimConfig::haco(),
        Some(d) => cfg.traffic_density = d.parse().expect("density is a number or `haco`"),
        None => {}
    }
    if let Some(p) = std::env::var("SLOW").ok().and_then(|s| s.parse().ok()) {
        cfg.slow_mover_prob = p;
    }
    let verbose = std::env::var("VERBOSE").is_ok();
    // TRACE=seed prints every 10th tick of that scene: where the ego is and the nearest
    // traffic vehicle (in the ego's frame).
    let trace: Option<u64> = std::env::var("TRACE").ok().and_then(|s| s.parse().ok());
    let mut env = DrivingEnv::new(cfg).expect("valid config");
    let mut obs = vec![0.0f32; OBS_DIM];
    let (mut ok, mut crash_v, mut crash_o, mut oor, mut timeout) = (0, 0, 0, 0, 0);
    let mut steps_total = 0u64;
    for seed in split.seeds() {
        env.reset(seed, &mut obs);
        loop {
            let a = env.expert_action();
            if trace == Some(seed) && env.steps().is_multiple_of(10) {
                let loc = env.ego_location();
                let lane = env.map().lane(loc.lane);
                let pose = env.ego().pose;
                let mut near: Vec<_> = env
                    .traffic()
                    .iter()
                    .filter(|v| v.active)
                    .map(|v| (pose.to_local(v.obb().center), v.speed, v.lane))
                    .filter(|(q, _, _)| q.norm2() < 30.0 * 30.0)
                    .collect();
                near.sort_by(|a, b| a.0.norm2().total_cmp(&b.0.norm2()));
                let near: Vec<String> =
                    near.iter().take(4).map(|(q, v, l)| format!("({:+.1},{:+.1}) v{v:.1} L{l}", q.x, q.y)).collect();
                if env.steps().is_multiple_of(100) {
                    // Standing traffic by lane kind, and how long ring-entry waiters have waited.
                    let mut stand = std::collections::BTreeMap::new();
                    for v in env.traffic().iter().filter(|v| v.active && v.speed < 0.5) {
                        let l = env.map().lane(v.lane);
                        *stand.entry(format!("{:?}/L{}", l.kind, v.lane)).or_insert(0) += 1;
                    }
                    println!("  standing {stand:?}");
                    for v in env.traffic().iter().filter(|v| v.active && v.speed < 0.5) {
                        let l = env.map().lane(v.lane);
                        // What stands in front of it: the nearest vehicle (or the ego) ahead.
                        let vp = v.obb();
                        let ahead = env
                            .traffic()
                            .iter()
                            .filter(|o| o.active)
                            .map(|o| (o.obb().center, o.lane, o.speed))
                            .chain(std::iter::once((pose.pos, u32::MAX, env.ego().speed)))
                            .map(|(c, ln, sp)| {
                                let d = c - vp.center;
                                (d.dot(vp.axis), d.dot(V2::new(-vp.axis.y, vp.axis.x)), ln, sp)
                            })
                            .filter(|&(x, y, _, _)| x > 0.5 && x < 30.0 && y.abs() < 3.0)
                            .min_by(|a, b| a.0.total_cmp(&b.0));
                        print!("    ahead {ahead:.1?}");
                        println!(
                            "    L{} {:?} s {:.1}/{:.1} d {:+.2} next {:?} wait {} succ {:?} yields {}",
                            v.lane,
                            l.kind,
                            v.s,
                            l.length(),
                            v.d,
                            v.next,
                            v.wait,
                            l.successors,
                            l.yields.len()
                        );
                    }
                }
                println!(
                    "t{} lane {} {:?} s {:.1}/{:.1} v {:.1} action ({:+.2},{:+.2}) near {}",
                    env.steps(),
                    loc.lane,
                    lane.kind,
                    loc.s,
                    lane.length(),
                    env.ego().speed,
                    a.steer,
                    a.accel,
                    near.join(" ")
                );
            }
            let out = env.step(&[a.steer, a.accel], &mut obs);
            if out.done() {
                let i = out.info;
                steps_total += i.step as u64;
                if i.success {
                    ok += 1;
                } else if i.crash_vehicle {
                    crash_v += 1;
                } else if i.crash_object {
                    crash_o += 1;
                } else if i.out_of_road {
                    oor += 1;
                } else {
                    timeout += 1;
                }
                if verbose && !i.success {
                    let kinds: Vec<_> = env.map().blocks.iter().map(|b| format!("{:?}", b.kind)).collect();
                    println!(
                        "seed {seed}: cv={} co={} oor={} to={} step {} completion {:.2} lane {:?} blocks {:?}",
                        i.crash_vehicle,
                        i.crash_object,
                        i.out_of_road,
                        i.timeout,
                        i.step,
                        i.route_completion,
                        env.ego_location(),
                        kinds
                    );
                }
                break;
            }
        }
    }
    let n = split.count;
    println!(
        "split {} ({} scenes, density {}): success {}/{n} = {:.1} %; crash vehicle {crash_v}, crash object {crash_o}, out of road {oor}, timeout {timeout}; mean episode {:.0} steps",
        split.name,
        n,
        env.config().traffic_density,
        ok,
        100.0 * ok as f64 / n as f64,
        steps_total as f64 / n as f64
    );
}
