//! Diagnostic: the imitation ceiling of the actor network on the learning world. DAgger
//! with ideal labels: every state the learner visits is labelled with the privileged
//! expert's action, the data are aggregated and the actor is trained on them by
//! behaviour cloning alone; after each round the actor drives the test scenes alone (no
//! human, no safety layer). No human-in-the-loop learner that imitates this expert can
//! do better than this ceiling with the same observation and network.
//!
//! `cargo run --release -p rail-train --example dagger_probe -- [rounds] [ticks_per_round]
//! [updates_per_round] [width] [mask_last_action 0|1] [observation v1|v2] [seed] [scenes]`
//! (defaults 6 5000 4000 256 0 v2 0 20). Round 0 executes the expert with a piecewise
//! constant steering offset (uniform in +-0.3) so recoveries are covered; later rounds
//! execute the learner's deterministic action. The standardisation uses round 0's data.
//! The world is the learning loop's default (the HACO preset).
//!
//! Environment variables, for ablations: `ACCIDENT=p`, `DENSITY=d` and `SLOW=p` set the
//! accident probability, the traffic density and the share of slow movers;
//! `DROP=scan,rates,nearest` holds those observation blocks at a constant; `SD_FLOOR=x`
//! (default 0.01) floors the standardisation's deviation and `CLIP=c` clips standardised
//! entries to `[-c, c]`; `SAFE=1` runs the world in SafeMetaDrive's mode (crashes do not
//! end the episode); `EXTRA=route` appends a lane-level navigation cue, `EXTRA=lanes` the
//! expert's own lane-choice inputs, `EXTRA=intent` an oracle of the expert's lane intent
//! and `EXTRA=intent_learned` the same intent predicted by a classifier the probe trains
//! beside the actor (see `main`); `NORM=none|block` replaces the per-entry
//! standardisation by none (raw entries in `[0, 1]`) or by one mean and deviation per
//! block (each state entry, the nearest objects, the scan, the range rates); `TRACE=1`
//! prints the last 12 ticks of every failed test episode of the last round.
//!
//! `HUMAN=1` limits the labels to what a human in the loop gives, as HG-DAgger gets them:
//! from round 0 on the learner drives under the simulated human (the training default,
//! `HumanConfig::default()`), the human's action executes while it has taken over, and
//! only those ticks are labelled (with the intent cues, the human's own intent); a round
//! is then `ticks_per_round` environment steps, so 6 rounds are the 30K-step budget.
//! With it, `LANE_OFFSET=m` and `FREE_LEVEL=f` set the human's motion-trigger lane offset
//! and density free level; `FINISH=1` makes a human who takes over while the expert is
//! changing lanes drive until the change is complete; `APPROVED=f` keeps the agent's own
//! actions on the ticks the human let pass as labels too (IWR's non-intervention rows)
//! and draws a share `f` of every batch from them. `MASK_STEER=1` also holds the steering
//! angle and the yaw rate at a constant (with `mask_last_action` 1: nothing that echoes
//! the last command is left).
//!
//! From round 1 on, each round also prints the learner's on-policy imitation error on the
//! states it visited (squared steering error against the expert's label, before training
//! on them), split by whether the expert is changing lanes there (its target lane is not
//! the current one) and by speed, and the lane-change states by why the expert changes:
//! the current lane does not keep the route (`route`), it is finishing a change it is half
//! way through (`half-way`), or it prefers a freer lane (`discretionary`).

use rail_core::Action;
use rail_sim::human::{HumanInput, HumanView, SimulatedHuman};
use rail_sim::{DrivingEnv, Env, ObsVersion, Scenes};
use rail_train::rail_loop::LoopConfig;
use rail_train::rng::rng_for;
use rail_train::{Batch, Sac, SacConfig};
use rand::Rng;

/// Longest hold of a committed lane-change intent (`COMMIT=1`), ticks (4 s).
const COMMIT_TICKS: u32 = 40;

fn arg<T: std::str::FromStr>(args: &[String], i: usize, d: T) -> T {
    args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let rounds: usize = arg(&args, 1, 6);
    let per_round: usize = arg(&args, 2, 5000);
    let updates: usize = arg(&args, 3, 4000);
    let width: usize = arg(&args, 4, 256);
    let mask = arg::<u8>(&args, 5, 0) == 1;
    let version: String = arg(&args, 6, "v2".to_string());
    let seed: u64 = arg(&args, 7, 0);
    let scenes: u64 = arg(&args, 8, 20);
    let floor: f64 = std::env::var("SD_FLOOR").ok().and_then(|s| s.parse().ok()).unwrap_or(1e-2);
    let clip: f32 = std::env::var("CLIP").ok().and_then(|s| s.parse().ok()).unwrap_or(f32::INFINITY);
    let trace_on = std::env::var_os("TRACE").is_some();
    let norm = std::env::var("NORM").unwrap_or_default();
    let mut cfg = LoopConfig::default();
    if version == "v2" {
        cfg.sim = cfg.sim.with_obs_v2();
    }
    if let Some(p) = std::env::var("ACCIDENT").ok().and_then(|s| s.parse().ok()) {
        cfg.sim.accident_prob = p;
    }
    if std::env::var_os("SAFE").is_some() {
        cfg.sim = cfg.sim.safe();
    }
    if let Some(d) = std::env::var("DENSITY").ok().and_then(|s| s.parse().ok()) {
        cfg.sim.traffic_density = d;
    }
    if let Some(p) = std::env::var("SLOW").ok().and_then(|s| s.parse().ok()) {
        cfg.sim.slow_mover_prob = p;
    }
    assert!(version == "v1" || cfg.sim.observation == ObsVersion::V2);
    let base_od = cfg.sim.obs_dim();
    // EXTRA=route appends a lane-level navigation cue: how far the route can be followed
    // without a lane change on the left, the current and the right lane (/ 100 m, 0 where
    // there is no such lane).
    // EXTRA=lanes appends the expert's own lane-choice inputs instead (an upper bound on
    // what lane-level perception could give): for the left, current and right lane the
    // free distance before a standing or slow occupant and the route run on it
    // (`Expert::lane_prospect`, / 200 m), and whether a change to the left / right lane
    // is safe now (`Expert::gap_ok`); 0 where there is no such lane.
    let extra_kind = std::env::var("EXTRA").unwrap_or_default();
    let extra = extra_kind == "route";
    let lanes_cue = extra_kind == "lanes";
    // EXTRA=intent appends an oracle: which way the expert's target lane lies (left, the
    // current lane, right; one-hot), in training and at test time alike. It bounds what
    // a policy that first decides its lane and then steers could reach.
    // EXTRA=intent_learned: the same one-hot, but the policy predicts it: a classifier
    // of the same shape as the actor is trained (cross-entropy) on the expert's intent of
    // every labelled state; the actor trains on the expert's intent and acts on the
    // classifier's argmax (rollouts and test scenes).
    let learned_intent = extra_kind == "intent_learned";
    let intent_cue = extra_kind == "intent" || learned_intent;
    let od = base_od
        + match (extra, lanes_cue, intent_cue) {
            (true, _, _) => 3,
            (_, true, _) => 8,
            (_, _, true) => 3,
            _ => 0,
        };
    let expert = rail_sim::Expert::default();
    // HUMAN=1 (see the docs above).
    let hitl = std::env::var_os("HUMAN").is_some();
    let mask_steer = std::env::var_os("MASK_STEER").is_some();
    // FINISH=1 (with HUMAN=1): a human who takes over while the expert is changing lanes
    // drives until the change is complete (the expert's intent is back to keeping).
    let finish = std::env::var_os("FINISH").is_some();
    let mut human_cfg = cfg.human;
    if let Some(x) = std::env::var("LANE_OFFSET").ok().and_then(|s| s.parse().ok()) {
        human_cfg.motion.lane_offset = x;
    }
    if let Some(x) = std::env::var("FREE_LEVEL").ok().and_then(|s| s.parse().ok()) {
        human_cfg.free_level = x;
    }
    let mut human = SimulatedHuman::new(human_cfg).unwrap();
    let mut env = DrivingEnv::new(cfg.sim.clone()).unwrap();
    let mut obs = vec![0.0f32; base_od];
    let mut rng = rng_for(seed, 0);
    let (mut xs, mut ys): (Vec<f32>, Vec<f32>) = (Vec::new(), Vec::new());
    // APPROVED=f (with HUMAN=1): the agent's own actions on the ticks the human let pass
    // are kept as labels too (IWR's non-intervention rows); a share f of every batch is
    // drawn from them.
    let approved: f64 = std::env::var("APPROVED").ok().and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let (mut xa, mut ya): (Vec<f32>, Vec<f32>) = (Vec::new(), Vec::new());
    let drop = std::env::var("DROP").unwrap_or_default();
    let lidar_at = cfg.sim.observation.lidar_at();
    let beams = cfg.sim.beams();
    let prep = |o: &mut [f32]| {
        if mask {
            o[5] = 0.5;
            o[6] = 0.5;
        }
        if mask_steer {
            o[4] = 0.5;
            o[7] = 0.5;
        }
        // Hold a block at a constant: the policy gets no information from it.
        if drop.contains("scan") {
            o[lidar_at..lidar_at + beams].fill(1.0);
        }
        if drop.contains("rates") && base_od > lidar_at + beams {
            o[lidar_at + beams..base_od].fill(0.5);
        }
        if drop.contains("nearest") && lidar_at > rail_sim::observation::STATE {
            o[rail_sim::observation::STATE..lidar_at].fill(0.5);
        }
    };
    let full = |env: &DrivingEnv, obs: &[f32]| -> Vec<f32> {
        let mut o = obs.to_vec();
        if extra {
            let map = env.map();
            let loc = env.ego_location();
            let lane = map.lane(loc.lane);
            for id in [lane.left, Some(loc.lane), lane.right] {
                o.push(id.map_or(0.0, |id| {
                    let (s, _) = map.lane(id).geom.frenet(env.ego().pose.pos);
                    (map.route_run(id, s, 100.0) / 100.0).clamp(0.0, 1.0) as f32
                }));
            }
        }
        if intent_cue {
            let way = expert.intent(env).index();
            for k in 0..3 {
                o.push(f32::from(u8::from(k == way)));
            }
        }
        if lanes_cue {
            let map = env.map();
            let lane = map.lane(env.ego_location().lane);
            let cruise = expert.cruise_in(env);
            let same_road = |id: Option<rail_sim::map::LaneId>| id.filter(|&id| map.lane(id).road == lane.road);
            for id in [same_road(lane.left), Some(env.ego_location().lane), same_road(lane.right)] {
                let (free, feasible) = id.map_or((0.0, 0.0), |id| expert.lane_prospect(env, id, cruise));
                o.push((free / 200.0).clamp(0.0, 1.0) as f32);
                o.push((feasible / 200.0).clamp(0.0, 1.0) as f32);
            }
            for id in [same_road(lane.left), same_road(lane.right)] {
                o.push(id.map_or(0.0, |id| f32::from(u8::from(expert.gap_ok(env, id)))));
            }
        }
        o
    };
    let nearest_at = rail_sim::observation::STATE;
    let block_ranges = |od: usize| -> Vec<(usize, usize)> {
        let mut r: Vec<(usize, usize)> = (0..nearest_at).map(|j| (j, j + 1)).collect();
        if lidar_at > nearest_at {
            r.push((nearest_at, lidar_at));
        }
        r.push((lidar_at, lidar_at + beams));
        if base_od > lidar_at + beams {
            r.push((lidar_at + beams, base_od));
        }
        r.extend((base_od..od).map(|j| (j, j + 1)));
        r
    };
    let mut sac = Sac::new(SacConfig {
        obs_dim: od,
        act_dim: 2,
        hidden: vec![width, width],
        actor_lr: 1e-3,
        seed,
        ..SacConfig::default()
    })
    .unwrap();
    sac.add_actor_loss(Box::new(rail_train::algo::BehaviourCloning::new(1000.0).unwrap()));
    let mut clf = rail_train::nn::Mlp::new(&[base_od, width, width, 3], &mut rng_for(seed, 7));
    let mut clf_opt = rail_train::nn::Adam::new(&clf, 1e-3);
    let mut clf_grads = clf.zeros_like();
    let mut clf_tape = rail_train::nn::Tape::new(&clf, 128);
    let seq = rail_train::nn::gemm::Par::Seq;
    // Overwrite the intent entries of a standardised actor input with the classifier's
    // choice (standardised the same way).
    // COMMIT=1 holds a predicted change, as a driver's indicator stays on: once the
    // classifier picks left or right, that intent stays until the ego is on another lane
    // (the change happened, or a new road began) or for at most `COMMIT_TICKS` ticks.
    let commit = std::env::var_os("COMMIT").is_some();
    let balance = std::env::var_os("BALANCE").is_some();
    let predict_intent = |clf: &rail_train::nn::Mlp,
                          tape: &mut rail_train::nn::Tape,
                          x: &mut [f32],
                          mu: &[f32],
                          sd: &[f32],
                          hold: &mut Option<(usize, u32, u32)>,
                          lane: u32| {
        let logits = clf.forward(&x[..base_od], 1, tape, seq);
        let mut way = (0..3).max_by(|&i, &j| logits[i].total_cmp(&logits[j])).unwrap_or(1);
        if commit {
            match *hold {
                Some((w, l0, k)) if l0 == lane && k < COMMIT_TICKS => {
                    way = w;
                    *hold = Some((w, l0, k + 1));
                }
                _ => *hold = if way == 1 { None } else { Some((way, lane, 1)) },
            }
        }
        for k in 0..3 {
            let j = base_od + k;
            x[j] = (f32::from(u8::from(k == way)) - mu[j]) / sd[j];
        }
    };
    let (mut mu, mut sd) = (vec![0.0f32; od], vec![1.0f32; od]);
    let mut hold: Option<(usize, u32, u32)>;
    let mut episode = 0u64;
    let mut a = [0.0f32; 2];
    for round in 0..=rounds {
        // Collect.
        let start = ys.len() / 2;
        // On-policy imitation error of the round's new states, split by whether the
        // expert is changing lanes there and by speed: [count, sum of squared steer error]
        // for (keeping, changing) x (v < 5, 5..9, >= 9 m/s).
        let mut err = [[[0.0f64; 2]; 3]; 2];
        // Change states by why the expert changes: [route, half-way, discretionary] x [n, sq err].
        let mut why = [[0.0f64; 2]; 3];
        let mut ticks = 0usize;
        let mut human_ticks = 0usize;
        while if hitl { ticks < per_round } else { ys.len() / 2 < start + per_round } {
            env.reset(Scenes::train().seed(episode), &mut obs);
            human.reset();
            hold = None;
            episode += 1;
            let mut off = 0.0f32;
            let mut finishing = false;
            loop {
                let e = env.expert_action();
                let mut o = full(&env, &obs);
                prep(&mut o);
                let mut label = true;
                let exec = if round == 0 && !hitl {
                    if rng.random::<f32>() < 0.05 {
                        off = rng.random_range(-0.3..=0.3);
                    }
                    if rng.random::<f32>() < 0.1 {
                        off = 0.0;
                    }
                    Action::new((e.steer + off).clamp(-1.0, 1.0), e.accel)
                } else {
                    let mut n = o.clone();
                    for j in 0..od {
                        n[j] = ((n[j] - mu[j]) / sd[j]).clamp(-clip, clip);
                    }
                    if learned_intent {
                        predict_intent(&clf, &mut clf_tape, &mut n, &mu, &sd, &mut hold, env.ego_location().lane);
                    }
                    sac.act(&n, true, &mut rng, &mut a);
                    let cruise = expert.cruise_in(&env);
                    let (target, _) = expert.target_lane(&env, cruise);
                    let changing = usize::from(target != env.ego_location().lane);
                    let v = env.ego().speed;
                    let bin = if v < 5.0 {
                        0
                    } else if v < 9.0 {
                        1
                    } else {
                        2
                    };
                    err[changing][bin][0] += 1.0;
                    let e2 = ((a[0] - e.steer) as f64).powi(2);
                    err[changing][bin][1] += e2;
                    if changing == 1 {
                        let map = env.map();
                        let loc = env.ego_location();
                        let lane = map.lane(loc.lane);
                        let here = expert.lane_score(&env, loc.lane, cruise);
                        let s_here = loc.s.clamp(0.0, lane.length());
                        let herr = rail_sim::math::wrap(env.ego().pose.heading - lane.geom.heading(s_here));
                        let side = if Some(target) == lane.left { 1.0 } else { -1.0 };
                        let k = if here < 1000.0 {
                            0
                        } else if loc.l * side > 0.3 * lane.width && herr * side > 0.01 {
                            1
                        } else {
                            2
                        };
                        why[k][0] += 1.0;
                        why[k][1] += e2;
                    }
                    let agent = Action::new(a[0], a[1]);
                    if hitl {
                        let view = HumanView { env: &env, action: agent, mean: Some(agent), tick: env.steps() };
                        let polled = human.poll(&view);
                        let mid_change = finish && expert.intent(&env) != rail_sim::LaneIntent::Keep;
                        finishing &= mid_change;
                        match polled.or(finishing.then_some(e)) {
                            Some(h) => {
                                human_ticks += 1;
                                finishing |= mid_change;
                                h
                            }
                            None => {
                                label = false;
                                if approved > 0.0 {
                                    xa.extend_from_slice(&o);
                                    ya.extend_from_slice(&[agent.steer, agent.accel]);
                                }
                                agent
                            }
                        }
                    } else {
                        agent
                    }
                };
                ticks += 1;
                if label {
                    xs.extend_from_slice(&o);
                    ys.extend_from_slice(&[e.steer, e.accel]);
                }
                if env.step_action(exec, Some(&mut obs)).done() {
                    break;
                }
            }
        }
        if round > 0 {
            let total: f64 = err.iter().flatten().map(|c| c[1]).sum();
            let mut line = format!("round {round} on-policy steer sq error {:.4}:", total / per_round as f64);
            for (c, name) in ["keep", "change"].iter().enumerate() {
                for (b, vname) in ["v<5", "v5-9", "v>=9"].iter().enumerate() {
                    let [k, e2] = err[c][b];
                    line += &format!(
                        " {name}/{vname} n {k} mse {:.4} share {:.2};",
                        e2 / k.max(1.0),
                        e2 / total.max(1e-12)
                    );
                }
            }
            println!("{line}");
            let mut line = format!("round {round} change states by reason:");
            for (k, name) in ["route", "half-way", "discretionary"].iter().enumerate() {
                line += &format!(
                    " {name} n {} mse {:.4} share {:.2};",
                    why[k][0],
                    why[k][1] / why[k][0].max(1.0),
                    why[k][1] / total.max(1e-12)
                );
            }
            println!("{line}");
        }
        if hitl {
            println!("round {round}: {ticks} ticks, human share {:.3}", human_ticks as f64 / ticks.max(1) as f64);
        }
        let n = ys.len() / 2;
        if round == 0 {
            let (mut m, mut v) = (vec![0.0f64; od], vec![0.0f64; od]);
            for r in xs.chunks_exact(od) {
                for j in 0..od {
                    m[j] += r[j] as f64 / n as f64;
                }
            }
            for r in xs.chunks_exact(od) {
                for j in 0..od {
                    v[j] += (r[j] as f64 - m[j]).powi(2) / n as f64;
                }
            }
            match norm.as_str() {
                // Raw entries in [0, 1], as MetaDrive's policies see them.
                "none" => {}
                // One mean and deviation per block (state entries each, the nearest
                // objects, the scan, the range rates): a beam that almost never sees
                // anything is not amplified when it does.
                "block" => {
                    let blocks = block_ranges(od);
                    for (a, b) in blocks {
                        let (bm, bv) = if b - a == 1 {
                            (m[a], v[a])
                        } else {
                            let bm = m[a..b].iter().sum::<f64>() / (b - a) as f64;
                            let bv = (a..b).map(|j| v[j] + (m[j] - bm).powi(2)).sum::<f64>() / (b - a) as f64;
                            (bm, bv)
                        };
                        for j in a..b {
                            mu[j] = bm as f32;
                            sd[j] = bv.sqrt().max(floor) as f32;
                        }
                    }
                }
                _ => {
                    mu = m.iter().map(|&x| x as f32).collect();
                    sd = v.iter().map(|x| x.sqrt().max(floor) as f32).collect();
                }
            }
        }
        // Train on the aggregate.
        let bs = 128;
        let mut b = Batch::with_capacity(bs, od, 2);
        b.takeover.fill(1.0);
        let mut last = 0.0;
        let na = ya.len() / 2;
        for _ in 0..updates {
            for k in 0..bs {
                let (src_x, src_y, i) = if na > 0 && (k as f64) < approved * bs as f64 {
                    (&xa, &ya, rng.random_range(0..na))
                } else {
                    (&xs, &ys, rng.random_range(0..n))
                };
                let row = &mut b.obs[k * od..(k + 1) * od];
                row.copy_from_slice(&src_x[i * od..(i + 1) * od]);
                for j in 0..od {
                    row[j] = ((row[j] - mu[j]) / sd[j]).clamp(-clip, clip);
                }
                let (o, no) = (b.obs[k * od..(k + 1) * od].to_vec(), &mut b.next_obs[k * od..(k + 1) * od]);
                no.copy_from_slice(&o);
                b.actions[2 * k..2 * k + 2].copy_from_slice(&src_y[2 * i..2 * i + 2]);
            }
            last = sac.update(&b).aux[0].1 / 1000.0;
        }
        if learned_intent {
            // Softmax cross-entropy on the expert's intent, the same batches' size and
            // number of updates as the actor's.
            let mut x = vec![0.0f32; bs * base_od];
            let mut dy = vec![0.0f32; bs * 3];
            let mut labels = vec![0usize; bs];
            let mut correct = 0usize;
            for u in 0..updates {
                for (k, label) in labels.iter_mut().enumerate() {
                    let i = rng.random_range(0..n);
                    let row = &xs[i * od..(i + 1) * od];
                    for j in 0..base_od {
                        x[k * base_od + j] = ((row[j] - mu[j]) / sd[j]).clamp(-clip, clip);
                    }
                    *label = (0..3).find(|&c| row[base_od + c] > 0.5).unwrap_or(1);
                }
                let logits = clf.forward(&x, bs, &mut clf_tape, seq).to_vec();
                // BALANCE=1 weighs each row by the inverse frequency of its class in the
                // batch (changes are rare next to keeping the lane).
                let mut count = [0usize; 3];
                for &l in &labels {
                    count[l] += 1;
                }
                let weight = |c: usize| if balance { bs as f32 / (3.0 * count[c] as f32) } else { 1.0 };
                for k in 0..bs {
                    let l = &logits[3 * k..3 * k + 3];
                    let m = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let e: Vec<f32> = l.iter().map(|v| (v - m).exp()).collect();
                    let z: f32 = e.iter().sum();
                    for c in 0..3 {
                        dy[3 * k + c] =
                            weight(labels[k]) * (e[c] / z - f32::from(u8::from(c == labels[k]))) / bs as f32;
                    }
                    if u + 1 == updates && (0..3).max_by(|&i, &j| l[i].total_cmp(&l[j])) == Some(labels[k]) {
                        correct += 1;
                    }
                }
                clf.backward(&x, bs, &mut clf_tape, &dy, Some(&mut clf_grads), None, seq);
                clf_opt.step(&mut clf, &clf_grads);
            }
            println!("round {round}: intent classifier, last batch accuracy {:.2}", correct as f64 / bs as f64);
        }
        // Evaluate alone.
        let mut ends = [0u32; 5];
        let mut comp = 0.0f64;
        let mut kinds = std::collections::BTreeMap::new();
        let mut arrived_after_crash = 0u32;
        for i in 0..scenes {
            env.reset(Scenes::test().seed(i), &mut obs);
            hold = None;
            let mut trace = std::collections::VecDeque::new();
            let mut crashed = false;
            loop {
                if trace_on {
                    let l = env.ego_location();
                    let e = env.expert_action();
                    trace.push_back(format!(
                        "  t{} {:?} lane {} s {:.1} l {:.2} v {:.1} last ({:.2},{:.2}) expert ({:.2},{:.2}) obs0-1 ({:.2},{:.2}) herr {:.2} kappa {:.2}",
                        env.steps(), env.ego_lane_kind(), l.lane, l.s, l.l, env.ego().speed, env.ego().last_action.steer, env.ego().last_action.accel, e.steer, e.accel, obs[0], obs[1], obs[2], obs[19]
                    ));
                    if trace.len() > 12 {
                        trace.pop_front();
                    }
                }
                let mut o = full(&env, &obs);
                prep(&mut o);
                for j in 0..od {
                    o[j] = ((o[j] - mu[j]) / sd[j]).clamp(-clip, clip);
                }
                if learned_intent {
                    predict_intent(&clf, &mut clf_tape, &mut o, &mu, &sd, &mut hold, env.ego_location().lane);
                }
                sac.act(&o, true, &mut rng, &mut a);
                let out = env.step_action(Action::new(a[0], a[1]), Some(&mut obs));
                // In the safe world a crash does not end the episode: an arrival may
                // follow an event (arrival, not safe success).
                crashed |= out.info.crash() || out.info.out_of_road;
                if out.info.success && crashed {
                    arrived_after_crash += 1;
                }
                if out.done() {
                    let f = &out.info;
                    let k = if f.success {
                        0
                    } else if f.crash_vehicle {
                        1
                    } else if f.crash_object {
                        2
                    } else if f.out_of_road {
                        3
                    } else {
                        4
                    };
                    ends[k] += 1;
                    comp += f.route_completion as f64;
                    if k != 0 && trace_on && round == rounds {
                        println!("scene {i} ends {k}, last action ({:.2},{:.2})", a[0], a[1]);
                        for t in &trace {
                            println!("{t}");
                        }
                    }
                    if k != 0 {
                        *kinds
                            .entry(format!("{}@{:?}", ["", "veh", "obj", "oor", "time"][k], env.ego_lane_kind()))
                            .or_insert(0u32) += 1;
                    }
                    break;
                }
            }
        }
        println!(
            "round {round}: {n} labels, bc {last:.4}; {scenes} test scenes alone: arrived {} crash-vehicle {} crash-object {} out-of-road {} timeout {}; completion {:.2}; failures {kinds:?}; arrived after an event {arrived_after_crash}",
            ends[0],
            ends[1],
            ends[2],
            ends[3],
            ends[4],
            comp / scenes as f64
        );
    }
}
