//! Diagnostic: can the actor network imitate rail-sim's expert from its observation at
//! all? Collects expert-labelled data on training scenes (executing the expert with
//! steering noise so off-route states are covered), trains the actor by the
//! behaviour-cloning term only, and drives test scenes alone (no human, no safety layer).
//!
//! `cargo run --release -p rail-train --example bc_probe -- [updates] [mask_last_action 0|1]
//! [steer_noise] [width] [lr] [standardise 0|1] [observation v1|v2] [drop none|rates|nearest|both]
//! [seed]` (defaults 20000 0 0.3 64 1e-3 0 v1 none 1; the seed draws the data's noise, the
//! batches and the sampled actions, and `seed - 1` the network's initialisation). `drop` holds observation v2's range-rate
//! and/or nearest-object entries at 0.5 (no information), to measure what each adds.
//! The data: 30,000 expert-labelled ticks on training scenes, the expert executed with a
//! piecewise-constant steering offset uniform in `[-steer_noise, steer_noise]` (so the
//! labels cover recoveries); the standardisation uses this data's own mean and deviation.

use rail_core::Action;
use rail_sim::{observation as ob, DrivingEnv, Env, ObsVersion, Scenes};
use rail_train::rail_loop::LoopConfig;
use rail_train::rng::rng_for;
use rail_train::{Batch, Sac, SacConfig};
use rand::Rng;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let updates: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let mask = args.get(2).is_some_and(|s| s == "1");
    let noise: f32 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.3);
    let width: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(64);
    let lr: f32 = args.get(5).and_then(|s| s.parse().ok()).unwrap_or(1e-3);
    let norm = args.get(6).is_some_and(|s| s == "1");
    let version = args.get(7).map_or("v1", |s| s.as_str());
    let drop = args.get(8).map_or("none", |s| s.as_str()).to_string();
    let mut cfg = LoopConfig::default();
    match version {
        "v1" => {}
        "v2" => cfg.sim = cfg.sim.with_obs_v2(),
        v => panic!("observation `{v}`: expected v1 or v2"),
    }
    let obs_dim = cfg.sim.obs_dim();
    let beams = cfg.sim.beams();
    let v2 = cfg.sim.observation == ObsVersion::V2;
    assert!(v2 || drop == "none", "drop needs observation v2");
    let mut env = DrivingEnv::new(cfg.sim.clone()).unwrap();
    let mut obs = vec![0.0f32; obs_dim];
    let seed: u64 = args.get(9).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut rng = rng_for(seed, 0);
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    let prep = |o: &mut [f32]| {
        if mask {
            o[5] = 0.5;
            o[6] = 0.5;
        }
        if drop == "rates" || drop == "both" {
            o[ob::LIDAR_V2 + beams..].fill(0.5);
        }
        if drop == "nearest" || drop == "both" {
            o[ob::NEAREST_AT..ob::LIDAR_V2].fill(0.5);
        }
    };
    let mut e = 0;
    while xs.len() < 30_000 * obs_dim {
        env.reset(Scenes::train().seed(e), &mut obs);
        e += 1;
        let mut off = 0.0f32;
        loop {
            let a = env.expert_action();
            let mut o = obs.clone();
            prep(&mut o);
            xs.extend_from_slice(&o);
            ys.extend_from_slice(&[a.steer, a.accel]);
            if rng.random::<f32>() < 0.05 {
                off = rng.random_range(-noise..=noise);
            }
            if rng.random::<f32>() < 0.1 {
                off = 0.0;
            }
            let exec = Action::new((a.steer + off).clamp(-1.0, 1.0), a.accel);
            if env.step_action(exec, Some(&mut obs)).done() {
                break;
            }
        }
    }
    let n = xs.len() / obs_dim;
    let (mut mu, mut sd) = (vec![0.0f64; obs_dim], vec![0.0f64; obs_dim]);
    for r in xs.chunks_exact(obs_dim) {
        for j in 0..obs_dim {
            mu[j] += r[j] as f64 / n as f64;
        }
    }
    for r in xs.chunks_exact(obs_dim) {
        for j in 0..obs_dim {
            sd[j] += (r[j] as f64 - mu[j]).powi(2) / n as f64;
        }
    }
    let sd: Vec<f32> = sd.iter().map(|v| v.sqrt().max(1e-2) as f32).collect();
    let mu: Vec<f32> = mu.iter().map(|&v| v as f32).collect();
    let normalize = |o: &mut [f32]| {
        if norm {
            for j in 0..obs_dim {
                o[j] = (o[j] - mu[j]) / sd[j];
            }
        }
    };
    for r in xs.chunks_exact_mut(obs_dim) {
        normalize(r);
    }
    eprintln!("{n} samples from {e} training episodes");
    let mut sac = Sac::new(SacConfig {
        obs_dim,
        act_dim: 2,
        hidden: vec![width, width],
        actor_lr: lr,
        // seed - 1: the default run (seed 1) initialises as before the option existed.
        seed: seed.wrapping_sub(1),
        ..SacConfig::default()
    })
    .unwrap();
    sac.add_actor_loss(Box::new(rail_train::algo::BehaviourCloning::new(1000.0).unwrap()));
    let bs = 128;
    let mut b = Batch::with_capacity(bs, obs_dim, 2);
    b.takeover.fill(1.0);
    for u in 0..updates {
        for k in 0..bs {
            let i = rng.random_range(0..n);
            b.obs[k * obs_dim..(k + 1) * obs_dim].copy_from_slice(&xs[i * obs_dim..(i + 1) * obs_dim]);
            b.next_obs[k * obs_dim..(k + 1) * obs_dim].copy_from_slice(&xs[i * obs_dim..(i + 1) * obs_dim]);
            b.actions[2 * k..2 * k + 2].copy_from_slice(&ys[2 * i..2 * i + 2]);
        }
        let s = sac.update(&b);
        if u % 5000 == 0 {
            eprintln!("update {u}: bc {:.5}", s.aux[0].1 / 1000.0);
        }
    }
    let (mut succ, mut crash, mut oor, mut ticks) = (0, 0, 0, 0u64);
    let mut a = [0.0f32; 2];
    let mut err = [0.0f64; 2];
    for i in (0..n).step_by(7) {
        sac.act(&xs[i * obs_dim..(i + 1) * obs_dim], true, &mut rng, &mut a);
        for j in 0..2 {
            err[j] += ((a[j] - ys[2 * i + j]) as f64).powi(2);
        }
    }
    let m = n.div_ceil(7) as f64;
    print!("train MSE steer {:.4} accel {:.4}; ", err[0] / m, err[1] / m);
    let mut rc = Vec::new();
    for i in 0..20 {
        env.reset(Scenes::test().seed(i), &mut obs);
        loop {
            let mut o = obs.clone();
            prep(&mut o);
            normalize(&mut o);
            sac.act(&o, true, &mut rng, &mut a);
            let out = env.step_action(Action::new(a[0], a[1]), Some(&mut obs));
            ticks += 1;
            if out.done() {
                succ += out.info.success as u32;
                crash += out.info.crash() as u32;
                oor += out.info.out_of_road as u32;
                rc.push(format!("{:.2}", out.info.route_completion));
                break;
            }
        }
    }
    println!("obs {version} drop {drop} dim {obs_dim} seed {seed}; mask {mask} noise {noise} updates {updates}: 20 test scenes alone: success {succ} crash {crash} out-of-road {oor} mean ticks {:.0} width {width} lr {lr} norm {norm}; completion {rc:?}", ticks as f64 / 20.0);
}
