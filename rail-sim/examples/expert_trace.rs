//! Trace the privileged expert through one scene: every `every` steps (default 20), the
//! ego's lane and the expert's target lane with its score, position, speed and action,
//! and the traffic within 40 m (lane, position, speed, steps it has stood waiting). A
//! diagnostic for the scenes `expert_eval` reports as failures.
//!
//! `cargo run --release -p rail-sim --example expert_trace -- SEED [density|haco] [every]`
//!
//! `WHY=1` also prints, for every vehicle that has stood for more than 10 s, its leader
//! and whether a ring entry's gap acceptance holds it; `WARM=k` first drives scene `k` in
//! the same environment (the trace must not change: a scene's outcome does not depend on
//! what ran before it).

use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

// (`is_multiple_of` needs Rust 1.87; the workspace supports 1.85.)
#[allow(clippy::manual_is_multiple_of)]
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).and_then(|s| s.parse().ok()).expect("a scene seed");
    let mut cfg = SimConfig::default();
    match args.get(2).map(String::as_str) {
        Some("haco") => cfg = SimConfig::haco(),
        Some(d) => cfg.traffic_density = d.parse().expect("density is a number or `haco`"),
        None => {}
    }
    let every: u32 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20);
    let mut env = DrivingEnv::new(cfg).expect("valid config");
    let mut obs = vec![0.0f32; OBS_DIM];

    // WARM=k first drives scene k to its end in the same environment (the outcome of a
    // scene must not depend on what ran before it).
    if let Some(k) = std::env::var("WARM").ok().and_then(|s| s.parse().ok()) {
        env.reset(k, &mut obs);
        while !env.step_action(env.expert_action(), Some(&mut obs)).done() {}
    }
    env.reset(seed, &mut obs);
    loop {
        let a = env.expert_action();
        if env.steps() % every == 0 {
            let l = env.ego_location();
            let e = env.ego();
            let ex = rail_sim::Expert::default();
            let (target, here) = ex.target_lane(&env, ex.cruise_in(&env));
            print!(
                "t{} {:?} lane {} -> {target} ({here:.0}) s {:.1} l {:.2} v {:.1} a ({:.2},{:.2}) |",
                env.steps(),
                env.ego_lane_kind(),
                l.lane,
                l.s,
                l.l,
                e.speed,
                a.steer,
                a.accel
            );
            for (i, v) in env.traffic().iter().enumerate() {
                if v.active && (v.pose.pos - e.pose.pos).norm() < 40.0 {
                    print!(" #{i} L{} s{:.0} v{:.1} w{}", v.lane, v.s, v.speed, v.wait);
                }
            }
            println!();
            // WHY=1: for every vehicle standing for more than 10 s, what holds it: its
            // leader on its lanes and whether a ring entry's gap acceptance stops it.
            if std::env::var_os("WHY").is_some() {
                let map = env.map();
                for (i, v) in env.traffic().iter().enumerate() {
                    if !v.active || v.wait < 100 {
                        continue;
                    }
                    let me = rail_sim::traffic::Occ::Traffic(i as u16);
                    let lead = env.lane_index().leader(map, v.lane, v.s, me, 60.0, |l| {
                        if l == v.lane {
                            v.next
                        } else {
                            map.lane(l).successors.first().copied()
                        }
                    });
                    let stop =
                        rail_sim::traffic::entry_stop(map, env.traffic(), env.lane_index(), i, 0.1 * v.wait as f64);
                    println!(
                        "    #{i} {:?} L{} next {:?} s {:.1} waits {} leader {:?} entry_stop {:?}",
                        map.lane(v.lane).kind,
                        v.lane,
                        v.next,
                        v.s,
                        v.wait,
                        lead.map(|n| (n.who, (n.dist * 10.0).round() / 10.0, n.speed)),
                        stop
                    );
                }
            }
        }
        let out = env.step(&[a.steer, a.accel], &mut obs);
        if out.done() {
            println!("end {:?}", out.info);
            break;
        }
    }
}
