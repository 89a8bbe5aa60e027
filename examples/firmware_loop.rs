//! rail-core used the way firmware uses it: a fixed-rate 10 Hz loop over the recorded
//! rail-stream input (curvature fault, TTC collapse, LiDAR shift, NaN sensors, bad
//! policy actions, human takeovers), one `step` and one `feedback` per tick, no
//! allocation in the loop, and one audit line per tick.
//!
//! ```text
//! cargo run --release --example firmware_loop                 # human-readable audit lines
//! cargo run --release --example firmware_loop -- --bits       # the firmware's bit-pattern lines
//! cargo run --release --example firmware_loop -- --realtime   # really wait 100 ms per tick
//! ```
//!
//! `--bits` prints exactly what the firmware image prints over semihosting
//! (`firmware/`), so `.ci/firmware.sh` can diff host and microcontroller bit for bit.

use rail_core::{Flags, Rail, StandardShields};
use std::fmt::Write as _;
use std::time::{Duration, Instant};

fn shield_name(shield: u8) -> &'static str {
    match shield {
        StandardShields::STEERING_GUARD => "steering_guard",
        StandardShields::BRAKE_BIAS => "brake_bias",
        StandardShields::SPEED_CAP => "speed_cap",
        _ => "unknown",
    }
}

fn flag_names(flags: Flags) -> String {
    let names: Vec<&str> = flags.names().collect();
    if names.is_empty() {
        "-".to_string()
    } else {
        names.join("|")
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut bits = false;
    let mut realtime = false;
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "--bits" => bits = true,
            "--realtime" => realtime = true,
            "-h" | "--help" => {
                println!("usage: firmware_loop [--bits] [--realtime]");
                return Ok(());
            }
            other => return Err(format!("unknown argument `{other}` (try --help)").into()),
        }
    }

    // Validated once, at start-up; the loop below only saturates.
    let mut rail: Rail = Rail::new(rail_stream::config()?)?;
    let period = Duration::from_millis(1000 / u64::from(rail_stream::RATE_HZ));
    let mut next = Instant::now();

    if bits {
        println!("{}", rail_stream::HEADER);
    } else {
        println!("tick segment          irs    ema    dominant  alpha  arm                     executed (steer, accel)  flags");
    }
    let mut text = String::with_capacity(256);
    let (mut engaged, mut overrides, mut worst_alpha) = (0u32, 0u32, 0.0f32);
    for i in 0..rail_stream::LEN {
        let (input, takeover) = rail_stream::tick(i);
        let out = rail.step(&input);
        let fb = rail.feedback(takeover);
        let a = &out.audit;

        if bits {
            let line = rail_stream::line(&out, &fb).map_err(|_| "bit-pattern line overflowed its buffer")?;
            println!("{line}");
        } else {
            text.clear();
            let arm = match a.arm {
                Some(k) => {
                    let arm = rail.config().bandit.arms[usize::from(k)];
                    format!("{k} {}@{:.2}", shield_name(arm.shield), arm.gain)
                }
                None => "-".to_string(),
            };
            write!(
                text,
                "{:04} {:<16} {:.3}  {:.3}  {:<9} {:.3}  {:<23} ({:+.3}, {:+.3})         {}",
                a.tick,
                rail_stream::segment(i).name(),
                a.irs,
                a.irs_ema,
                a.dominant.name(),
                a.alpha,
                arm,
                out.executed.steer,
                out.executed.accel,
                flag_names(a.flags),
            )?;
            if fb.successes > 0 || fb.failures > 0 {
                write!(text, "  feedback +{} -{}", fb.successes, fb.failures)?;
            }
            println!("{text}");
        }
        engaged += u32::from(a.arm.is_some());
        overrides += u32::from(a.human_override());
        worst_alpha = worst_alpha.max(a.alpha);

        if realtime {
            next += period;
            if let Some(wait) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }
    let st = rail.state();
    let summary = format!(
        "{} ticks: shield engaged on {engaged}, human override on {overrides}, max alpha {worst_alpha:.3}, \
         {} bandit updates, temperature {:.3}",
        rail_stream::LEN,
        st.bandit().updates(),
        st.bandit().temperature()
    );
    if bits {
        println!("# {summary}");
    } else {
        println!("{summary}");
    }
    Ok(())
}
