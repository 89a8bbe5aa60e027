//! Drive the privileged expert on one scene and write top-down pictures of it.
//!
//! `cargo run --release --example render_episode -- [SEED] [OUT_DIR]`
//! writes `OUT_DIR/episode-SEED.svg` (the whole episode: the ego's path coloured by
//! speed, blue slow to red fast, over the map with the final frame) and
//! `OUT_DIR/frame-SEED.svg` (the frame half-way through, with the LiDAR rays).

use rail_sim::render::{render_episode, render_frame};
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};
use rail_std::fsutil::write_atomic;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(1000);
    let dir = std::path::PathBuf::from(args.next().unwrap_or_else(|| ".".into()));
    std::fs::create_dir_all(&dir)?;
    let mut env = DrivingEnv::new(SimConfig::default())?;
    let mut obs = vec![0.0f32; OBS_DIM];
    env.reset(seed, &mut obs);
    let mut path = vec![(env.ego().pose.pos, env.ego().speed)];
    let mut frames = Vec::new();
    let info = loop {
        let a = env.expert_action();
        let out = env.step(&[a.steer, a.accel], &mut obs);
        path.push((env.ego().pose.pos, env.ego().speed));
        if out.info.step % 50 == 0 {
            frames.push(render_frame(&env));
        }
        if out.done() {
            break out.info;
        }
    };
    let episode = dir.join(format!("episode-{seed}.svg"));
    write_atomic(&episode, render_episode(&env, &path).as_bytes())?;
    let frame = dir.join(format!("frame-{seed}.svg"));
    let mid = frames.get(frames.len() / 2).cloned().unwrap_or_else(|| render_frame(&env));
    write_atomic(&frame, mid.as_bytes())?;
    println!(
        "scene {seed}: {} after {} steps (route completion {:.0} %); wrote {} and {}",
        if info.success {
            "success"
        } else if info.crash() {
            "crash"
        } else if info.out_of_road {
            "out of road"
        } else {
            "timeout"
        },
        info.step,
        100.0 * info.route_completion,
        episode.display(),
        frame.display()
    );
    Ok(())
}
