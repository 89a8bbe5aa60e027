//! Summarise an audit log: IRS histogram, time per dominant cue, shield and arm use,
//! authority statistics, takeovers and input faults.
//!
//! ```text
//! cargo run --release --example audit_summary -- run.jsonl   # or run.csv
//! cargo run --release --example audit_summary                # demo: drive, log, replay
//! ```
//!
//! Without an argument it first drives rail-core over a synthetic 2,000-tick stream
//! (lead-vehicle braking, a steering fault, a LiDAR spoof, takeovers, NaN inputs),
//! writes the audit log as JSON lines and as CSV, records the input stream, replays it
//! bit for bit, and then summarises the log it wrote.

use rail_std::audit::{read_log_file, AuditWriter, ReadMode};
use rail_std::config::{ConfigFile, OodSection};
use rail_std::ood::{CalibrationOptions, OodCalibration};
use rail_std::replay::{read_recording_file, Recorder, Recording};
use rail_std::summary::LogSummary;
use rail_std::synth::{self, SyntheticLidar};
use std::path::PathBuf;

fn demo() -> Result<PathBuf, Box<dyn std::error::Error>> {
    let dir = std::env::temp_dir().join(format!("rail-audit-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    // A calibrated OOD model for the synthetic LiDAR, so the spoof shows up as OOD risk.
    let mut lidar = SyntheticLidar::<72>::new(1 ^ 0x5eed);
    let train: Vec<[f32; 72]> = (0..3000).map(|_| lidar.scan()).collect();
    let held: Vec<[f32; 72]> = (0..1000).map(|_| lidar.scan()).collect();
    let (model, _) = OodCalibration::fit(&train, &held, &CalibrationOptions::default())?;
    let file = ConfigFile { ood: OodSection::inline(&model), ..ConfigFile::default() };
    let loaded = file.resolve(&dir.join("rail.toml"))?;

    let jsonl = dir.join("audit.jsonl");
    let csv = dir.join("audit.csv");
    let rec_path = dir.join("drive.rrec.jsonl");
    let mut json_log = AuditWriter::<_, 9>::create(&jsonl)?;
    let mut csv_log = AuditWriter::<_, 9>::create(&csv)?;
    let mut recorder = Recorder::new(std::fs::File::create(&rec_path)?, &loaded)?;
    for (input, takeover) in synth::drive(1, 2000) {
        let out = recorder.step(&input);
        recorder.feedback(takeover)?;
        json_log.write(&out.audit)?;
        csv_log.write(&out.audit)?;
    }
    drop(recorder);
    let recording: Recording<72> = read_recording_file(&rec_path)?;
    let replay = recording.replay()?;
    match &replay.mismatch {
        None => println!("replayed {} recorded ticks through a fresh controller: bit-exact", replay.ticks),
        Some(m) => println!("replay differs: {m}"),
    }
    let a = read_log_file::<9>(&jsonl, ReadMode::Strict)?.records;
    let b = read_log_file::<9>(&csv, ReadMode::Strict)?.records;
    let same = a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| rail_std::replay::first_difference(x, y).is_none());
    println!(
        "wrote {} ({} bytes) and {} ({} bytes); both read back identically: {same}\n",
        jsonl.display(),
        std::fs::metadata(&jsonl)?.len(),
        csv.display(),
        std::fs::metadata(&csv)?.len()
    );
    Ok(jsonl)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = match std::env::args().nth(1) {
        Some(p) => PathBuf::from(p),
        None => demo()?,
    };
    let log = read_log_file::<9>(&path, ReadMode::Strict)?;
    if let Some(t) = &log.truncated_tail {
        eprintln!("warning: {}: {t}", path.display());
    }
    println!("{}: {}", path.display(), LogSummary::from_records(&log.records));
    Ok(())
}
