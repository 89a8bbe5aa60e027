//! Diagnostic: drive the test scenes with a checkpoint's actor alone (no human, no
//! safety layer) and say how each episode ends and how far the actor is from the expert.
//!
//! `cargo run --release -p rail-train --example alone_probe -- RUN_DIR/checkpoints/step-N`

use rail_core::Action;
use rail_sim::{DrivingEnv, Env, Scenes};
use rail_train::eval::GreedyActor;
use rail_train::rail_loop::LoopConfig;
use rail_train::run_dir::RunDir;

fn main() {
    let ck = std::path::PathBuf::from(std::env::args().nth(1).expect("checkpoint dir"));
    let sac = RunDir::load_learner::<rail_train::algo::Sac>(&ck).unwrap();
    let mut pi = GreedyActor::new(sac.policy_net());
    let rp = rail_train::buffer::Replay::load(&ck.join("replay.safetensors")).unwrap();
    let mut b = rail_train::Batch::default();
    let mut r = rail_train::rng::rng_for(0, 0);
    rp.clone().sample(4096, &mut b, &mut r).unwrap();
    let (mut e_h, mut n_h, mut e_a) = ([0.0f64; 2], 0, [0.0f64; 2]);
    // The observation layout of the run: v1 unless the replay's rows are v2's length.
    let od = b.obs.len() / b.size;
    let mut sim = LoopConfig::default().sim;
    if od != sim.obs_dim() {
        sim = sim.with_obs_v2();
        assert_eq!(od, sim.obs_dim(), "replay rows of {od} values are neither v1 nor v2");
    }
    for k in 0..b.size {
        let a = pi.act(&b.obs[k * od..(k + 1) * od]);
        let d = [(a.steer - b.actions[2 * k]) as f64, (a.accel - b.actions[2 * k + 1]) as f64];
        if b.takeover[k] > 0.0 {
            n_h += 1;
            e_h[0] += d[0].abs();
            e_h[1] += d[1].abs();
        } else {
            e_a[0] += d[0].abs();
            e_a[1] += d[1].abs();
        }
    }
    println!(
        "replay human rows {n_h}/{}: mean |steer err| {:.3} |accel err| {:.3}; agent rows |steer-exec| {:.3}",
        b.size,
        e_h[0] / n_h as f64,
        e_h[1] / n_h as f64,
        e_a[0] / (b.size - n_h).max(1) as f64
    );
    let mut env = DrivingEnv::new(sim).unwrap();
    let mut obs = vec![0.0f32; od];
    let (mut succ, mut crash, mut oor) = (0, 0, 0);
    let (mut ds, mut da, mut n) = (0.0f64, 0.0f64, 0u64);
    // TRACE=k prints every tick of test episode k: the actor's and the expert's action
    // and where the ego is on its lane.
    let trace: Option<u64> = std::env::var("TRACE").ok().and_then(|s| s.parse().ok());
    for i in 0..10 {
        env.reset(Scenes::test().seed(i), &mut obs);
        loop {
            let a = pi.act(&obs);
            let e = env.expert_action();
            if trace == Some(i) {
                let loc = env.ego_location();
                println!(
                    "t{} lane {} s {:.1} l {:+.2} v {:.1} actor ({:+.2},{:+.2}) expert ({:+.2},{:+.2})",
                    env.steps(),
                    loc.lane,
                    loc.s,
                    loc.l,
                    env.ego().speed,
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
                succ += out.info.success as u32;
                crash += out.info.crash() as u32;
                oor += out.info.out_of_road as u32;
                print!(
                    "[{} t{} rc{:.2} v{:.1}] ",
                    if out.info.success {
                        "ok"
                    } else if out.info.crash() {
                        "crash"
                    } else if out.info.out_of_road {
                        "oor"
                    } else {
                        "to"
                    },
                    out.info.step,
                    out.info.route_completion,
                    out.info.speed
                );
                break;
            }
        }
    }
    println!(
        "\nsuccess {succ} crash {crash} oor {oor}; mean |steer - expert| {:.3} |accel - expert| {:.3}",
        ds / n as f64,
        da / n as f64
    );
}
