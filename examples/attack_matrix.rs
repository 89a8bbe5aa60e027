//! The attack matrix: the privileged expert alone, the expert watched by the simulated
//! human, and the expert behind RAIL's safety layer (rail-core defaults) watched by the
//! human, under every attack model, on the held-out test scenes; prints the arrival rate
//! (MetaDrive's success), the safe-success rate (arrival with no event), the attack
//! success rate (event within 3 s of a burst), violation rate (any crash or road
//! departure) and disengagement rate (episodes with a takeover) per attack.
//!
//! ```text
//! cargo run --release --example attack_matrix -- [scenes=20] [density=0.1]
//! ```
//!
//! The expert reads the true world, not the (tampered) sensors, so the LiDAR attacks
//! cannot fool it: their rows measure that the perception attacks leave the physics
//! alone; only CAN injection (and the combined attack) reaches the actuators. The LiDAR
//! attacks bite on what reads the sensors: RAIL's cues (third driver), learned policies.

use rail_sim::attack::eval::{matrix_markdown, Driver};
use rail_sim::human::{HumanConfig, SimulatedHuman};
use rail_sim::{DrivingEnv, Scenes, SimConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scenes: u64 = args.get(1).map(|s| s.parse().expect("scenes is a count")).unwrap_or(20);
    let mut sim = SimConfig::default();
    if let Some(d) = args.get(2) {
        sim.traffic_density = d.parse().expect("density is a number");
    }
    let split = Scenes::test();
    let seeds = split.start..split.start + scenes.min(split.count);
    let human = SimulatedHuman::new(HumanConfig::default()).expect("default human config is valid");
    let mut env = DrivingEnv::new(sim.clone()).expect("valid sim config");
    println!(
        "attack matrix: {} test scenes from seed {}, traffic density {}, bursts 5 s every 30 s, CAN |eta| in [0.25, 0.5] before the safety layer\n",
        seeds.end - seeds.start,
        split.start,
        sim.traffic_density
    );
    let table = matrix_markdown(&mut env, &Driver::ALL, &human, seeds).expect("default attack configs are valid");
    print!("{table}");
}
