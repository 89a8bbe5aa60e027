//! How much the simulated human drives an agent that is the expert plus zero-mean
//! Gaussian noise, or plus a constant steering bias, under the density rule (the
//! default `HumanConfig`) and the legacy rule, side by side.
//!
//! `cargo run --release -p rail-sim --example human_share [-- SCENES]`
//!
//! Every test scene (seeds 1000-1099, or the first `SCENES` of them), the default
//! `SimConfig`, no safety layer, no attack. The agent's action is
//! `sat(expert + (sigma z_s + bias, sigma z_a))` with `z` standard normal drawn from the
//! scene's seed (stream 77), so the output is deterministic; its mean action, which the
//! "judge mean" rows judge, is `sat(expert + (bias, 0))`. Per agent and rule it prints
//! the human's share of the ticks, takeovers per episode, both split by the reason each
//! takeover started with, and how the episodes ended (arrivals, crash or out-of-road
//! endings, timeouts). `DEBUG=1` also prints where each takeover of the expert agent
//! itself starts (there should be none).

use rail_core::Action;
use rail_sim::closed_loop::{ClosedLoop, NoLayer};
use rail_sim::expert_policy::standard_normal_pair;
use rail_sim::human::{HumanConfig, JudgedAction, Operator, PerReason, SimulatedHuman};
use rail_sim::rng::Rng;
use rail_sim::{DrivingEnv, Scenes, SimConfig, OBS_DIM};

#[derive(Clone, Copy)]
struct Agent {
    name: &'static str,
    sigma: f32,
    bias: f32,
}

#[derive(Default)]
struct Tally {
    ticks: u64,
    arrivals: u32,
    events: u32,
    timeouts: u32,
}

fn main() {
    let n: u64 = std::env::args().nth(1).map_or(100, |s| s.parse().expect("SCENES is a number"));
    let debug = std::env::var_os("DEBUG").is_some();
    let seeds: Vec<u64> = Scenes::test().seeds().take(n as usize).collect();
    let agents = [
        Agent { name: "expert", sigma: 0.0, bias: 0.0 },
        Agent { name: "noise 0.05", sigma: 0.05, bias: 0.0 },
        Agent { name: "noise 0.1", sigma: 0.1, bias: 0.0 },
        Agent { name: "noise 0.2", sigma: 0.2, bias: 0.0 },
        Agent { name: "noise 0.3", sigma: 0.3, bias: 0.0 },
        Agent { name: "steer bias +0.1", sigma: 0.0, bias: 0.1 },
        Agent { name: "steer bias +0.2", sigma: 0.0, bias: 0.2 },
        Agent { name: "steer bias +0.3", sigma: 0.0, bias: 0.3 },
    ];
    let rules = [
        ("density", HumanConfig::default()),
        ("density, judge mean", HumanConfig { judge: JudgedAction::Mean, ..HumanConfig::default() }),
        ("legacy", HumanConfig::legacy()),
    ];
    println!("{} test scenes (seeds {}-{}), default SimConfig", seeds.len(), seeds[0], seeds[seeds.len() - 1]);
    println!();
    println!(
        "| agent | rule | human share of ticks | takeovers / episode | share by reason: density / motion / danger / deviation | takeovers / episode by reason: density / motion / danger / deviation | arrivals | crash or out-of-road | timeouts |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for agent in agents {
        for (rule, cfg) in rules {
            let human = Operator::new(SimulatedHuman::new(cfg).expect("valid human config"));
            let env = DrivingEnv::new(SimConfig::default()).expect("valid sim config");
            let mut lp = ClosedLoop::new(env, NoLayer, Some(human), None);
            let mut tally = Tally::default();
            let mut obs = [0.0f32; OBS_DIM];
            for &seed in &seeds {
                let mut rng = Rng::new(seed, 77);
                lp.begin_episode(seed, &mut obs);
                let out = loop {
                    let e = lp.env.expert_action();
                    let (zs, za) = if agent.sigma > 0.0 { standard_normal_pair(&mut rng) } else { (0.0, 0.0) };
                    let s = agent.sigma as f64;
                    let mean = Action::new(e.steer + agent.bias, e.accel).saturate();
                    let a = Action::new(e.steer + (s * zs) as f32 + agent.bias, e.accel + (s * za) as f32).saturate();
                    let tick = lp.tick_with_mean(a, Some(mean), None);
                    if debug && agent.sigma == 0.0 && agent.bias == 0.0 && tick.human.first_step {
                        let l = lp.env.ego_location();
                        println!(
                            "seed {seed} t{} {:?} reason {:?} lane {} l {:.2} v {:.2} kind {:?}",
                            tick.t,
                            rule,
                            tick.human.reason,
                            l.lane,
                            l.l,
                            lp.env.ego().speed,
                            lp.env.ego_lane_kind()
                        );
                    }
                    if tick.outcome.done() {
                        break tick.outcome;
                    }
                };
                let i = out.info;
                tally.ticks += i.step as u64;
                if i.success {
                    tally.arrivals += 1;
                } else if i.crash() || i.out_of_road {
                    tally.events += 1;
                } else {
                    tally.timeouts += 1;
                }
            }
            let st = lp.human.as_ref().expect("a human").stats();
            let eps = seeds.len() as f64;
            let pct = |x: u32| 100.0 * x as f64 / tally.ticks as f64;
            let per = |x: u32| x as f64 / eps;
            let four = |r: &PerReason, f: &dyn Fn(u32) -> f64, prec: usize| {
                format!(
                    "{:.p$} / {:.p$} / {:.p$} / {:.p$}",
                    f(r.density),
                    f(r.motion),
                    f(r.danger),
                    f(r.deviation),
                    p = prec
                )
            };
            println!(
                "| {} | {} | {:.2} % | {:.2} | {} | {} | {} | {} | {} |",
                agent.name,
                rule,
                pct(st.takeover_steps),
                per(st.takeovers),
                four(&st.steps_by_reason, &pct, 2),
                four(&st.takeovers_by_reason, &per, 2),
                tally.arrivals,
                tally.events,
                tally.timeouts
            );
        }
    }
}
