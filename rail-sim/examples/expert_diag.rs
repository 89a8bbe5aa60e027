//! Diagnose the expert's failures: for each listed seed, print what the ego and the
//! vehicles around it do when it first stands still for long, and when it crashes.
//!
//! `cargo run --release -p rail-sim --example expert_diag -- [default|haco] SEED...`

use rail_sim::map::LaneKind;
use rail_sim::traffic::Occ;
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

fn describe(env: &DrivingEnv, what: &str) {
    let map = env.map();
    let ego = env.ego();
    let loc = env.ego_location();
    let lane = map.lane(loc.lane);
    let block = map.blocks[lane.block as usize].kind;
    println!(
        "  {what} at step {}: ego lane {} ({:?}, block {} {:?}) s {:.1} l {:.2} v {:.2}",
        env.steps(),
        loc.lane,
        lane.kind,
        lane.block,
        block,
        loc.s,
        loc.l,
        ego.speed
    );
    for (i, t) in env.traffic().iter().enumerate() {
        if !t.active {
            continue;
        }
        let rel = ego.pose.to_local(t.pose.pos);
        if rel.norm() > 35.0 {
            continue;
        }
        let tl = map.lane(t.lane);
        println!(
            "    veh {i}: rel ({:+.1}, {:+.1}) lane {} ({:?}) s {:.1}/{:.1} d {:+.2} v {:.2} a {:+.2} dormant {}",
            rel.x,
            rel.y,
            t.lane,
            tl.kind,
            t.s,
            tl.length(),
            t.d,
            t.speed,
            t.accel,
            t.dormant
        );
    }
    for (k, o) in env.objects().iter().enumerate() {
        let rel = ego.pose.to_local(o.pose.pos);
        if rel.norm() < 35.0 {
            let (so, lo) = map.lane(o.lane).geom.frenet(o.pose.pos);
            println!(
                "    object {k} {:?}: rel ({:+.1}, {:+.1}) lane {} s {so:.1} l {lo:+.2} half {:?}; ego heading err {:+.3}",
                o.kind,
                rel.x,
                rel.y,
                o.lane,
                o.obb.half,
                rail_sim::math::wrap(ego.pose.heading - lane.geom.heading(loc.s))
            );
        }
    }
    let e = rail_sim::expert::Expert::default();
    let cruise = e.cruise;
    let (target, here) = e.target_lane(env, cruise);
    println!(
        "    expert: target lane {target} score here {here:.1}; lanes of the road: {:?}",
        map.roads[lane.road as usize]
            .lanes
            .iter()
            .map(|&l| (l, e.lane_prospect(env, l, cruise), e.gap_ok(env, l)))
            .collect::<Vec<_>>()
    );
    // Follow the chain of leaders from the ego to whoever heads the queue.
    let index = env.lane_index();
    let mut who = index
        .leader_filtered(map, loc.lane, loc.s, Occ::Ego, 120.0, false, |l| {
            map.route_successor(l).or_else(|| map.lane(l).successors.first().copied())
        })
        .and_then(|n| n.who);
    let mut seen = Vec::new();
    print!("    chain:");
    while let Some(Occ::Traffic(j)) = who {
        if seen.contains(&j) {
            print!(" (cycle back to {j})");
            break;
        }
        seen.push(j);
        let t = &env.traffic()[j as usize];
        print!(" -> {j} [lane {} {:?} s {:.1} v {:.1}]", t.lane, map.lane(t.lane).kind, t.s, t.speed);
        let mut hop = 0;
        let lead = index.leader(map, t.lane, t.s, Occ::Traffic(j), 120.0, |l| {
            hop += 1;
            if hop == 1 && l == t.lane {
                t.next
            } else {
                map.lane(l).successors.first().copied()
            }
        });
        match lead {
            Some(n) => {
                print!(" gap {:.1}", n.dist - 0.5 * t.length);
                who = n.who;
                if n.who.is_none() {
                    print!(" -> merge-lane end");
                }
            }
            None => who = None,
        }
    }
    match who {
        Some(Occ::Ego) => print!(" -> EGO"),
        Some(Occ::Object(k)) => print!(" -> object {k}"),
        _ => {}
    }
    println!();
    let _ = LaneKind::Normal;
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cfg = if args.get(1).map(String::as_str) == Some("haco") { SimConfig::haco() } else { SimConfig::default() };
    let mut env = DrivingEnv::new(cfg).expect("valid config");
    let mut obs = vec![0.0f32; OBS_DIM];
    for seed in args[2..].iter().map(|s| s.parse::<u64>().expect("seed")) {
        println!("seed {seed}");
        env.reset(seed, &mut obs);
        let mut still = 0;
        let mut reported = false;
        loop {
            let a = env.expert_action();
            let out = env.step(&[a.steer, a.accel], &mut obs);
            still = if env.ego().speed < 0.1 { still + 1 } else { 0 };
            if still == 80 && !reported {
                describe(&env, "standing 8 s");
                reported = true;
            }
            if out.done() {
                let i = out.info;
                describe(
                    &env,
                    if i.crash() {
                        "crash"
                    } else if i.success {
                        "success"
                    } else {
                        "end"
                    },
                );
                break;
            }
        }
    }
}
