//! Step the env in a loop (for profiling): `cargo run --release -p rail-sim --example step_loop -- STEPS`.
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};
fn main() {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let mut env = DrivingEnv::new(SimConfig { map_blocks: 5, ..SimConfig::default() }).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    env.reset(1000, &mut obs);
    let mut actions = Vec::new();
    loop {
        let a = env.expert_action();
        actions.push([a.steer, a.accel]);
        if env.step(&[a.steer, a.accel], &mut obs).done() {
            break;
        }
    }
    env.reset(1000, &mut obs);
    let t = std::time::Instant::now();
    let mut k = 0;
    let mut r = 0.0;
    for _ in 0..n {
        if k == actions.len() {
            env.reset(1000, &mut obs);
            k = 0;
        }
        r += env.step(&actions[k], &mut obs).reward;
        k += 1;
    }
    let dt = t.elapsed().as_secs_f64();
    println!("{n} steps in {dt:.3} s: {:.0} steps/s (reward sum {r})", n as f64 / dt);
}
