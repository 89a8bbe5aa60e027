//! Configure the whole controller from a TOML file, and see what a bad file says.
//!
//! ```text
//! cargo run --example config_file               # write, edit, load, break
//! cargo run --example config_file -- rail.toml  # load and check your own file
//! ```

use rail_std::config::{self, ConfigFile};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    if let Some(p) = std::env::args().nth(1) {
        match config::load(&p) {
            Ok(l) => {
                println!(
                    "{p}: valid; weights {:?}, tau {}, horizon {}",
                    l.config.weights, l.config.authority.tau, l.config.bandit.horizon
                );
                return Ok(());
            }
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        }
    }
    let dir = std::env::temp_dir().join(format!("rail-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("rail.toml");

    // The default file is rail-core's defaults, every key spelled out.
    config::save(&path, &ConfigFile::default())?;
    let text = std::fs::read_to_string(&path)?;
    println!("--- {} (first lines) ---", path.display());
    text.lines().take(24).for_each(|l| println!("{l}"));
    println!("...\n");
    assert_eq!(config::load(&path)?.config, rail_core::RailConfig::<72>::default());

    // Only what differs from the defaults needs to be written.
    std::fs::write(&path, "[authority]\ntau = 0.25\nfull = 0.55\n\n[bandit]\nhorizon = 30\nseed = 7\n")?;
    let loaded = config::load(&path)?;
    let mut rail = loaded.rail()?;
    let out = rail.step(&rail_core::StepInput {
        cues: rail_core::CueInputs::clear(10.0),
        action: rail_core::Action::new(0.1, 0.2),
        human: None,
    });
    rail.feedback(false);
    println!(
        "loaded: tau {} full {} horizon {}; first tick executed {:?}\n",
        loaded.config.authority.tau, loaded.config.authority.full, loaded.config.bandit.horizon, out.executed
    );

    println!("--- what broken files say ---");
    let broken = [
        "[bandit]\nhorizn = 30\n",
        "[bandit]\nhorizon = 300\n",
        "[weights]\ncurvature = 0.5\nttc = 0.5\nood = 0.5\n",
        "[authority]\ntau = 0.3\nfull = 0.9\n",
        "[ood]\nmodel = \"missing.railood\"\n",
        "[ttc]\ntau = \"two\"\n",
        "[curvature\nkappa_max = 0.1\n",
        "[authority]\ntau = 0.3",
    ];
    for text in broken {
        std::fs::write(&path, text)?;
        match config::load(&path) {
            Ok(_) => println!("(unexpectedly valid)"),
            Err(e) => println!("{e}"),
        }
    }
    Ok(())
}
