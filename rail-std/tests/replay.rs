//! Recorded input streams replay bit for bit; a changed output is found at its tick.
#![allow(clippy::field_reassign_with_default, clippy::needless_range_loop)]

use rail_core::Action;
use rail_std::config::ConfigFile;
use rail_std::ood::{CalibrationOptions, OodCalibration};
use rail_std::replay::{read_recording, record, Recorder, Recording};
use rail_std::synth::{self, SyntheticLidar};

fn calibrated() -> rail_std::LoadedConfig<72> {
    let mut lidar = SyntheticLidar::<72>::new(11 ^ 0x5eed);
    let train: Vec<[f32; 72]> = (0..800).map(|_| lidar.scan()).collect();
    let held: Vec<[f32; 72]> = (0..400).map(|_| lidar.scan()).collect();
    let (model, _) = OodCalibration::fit(&train, &held, &CalibrationOptions::default()).unwrap();
    let mut file = ConfigFile::<72>::default();
    file.ood = rail_std::config::OodSection::inline(&model);
    file.resolve("rail.toml".as_ref()).unwrap()
}

#[test]
fn a_recorded_drive_replays_bit_exactly_through_a_file() {
    let loaded = calibrated();
    let stream = synth::drive(11, 600);
    let rec = record(&loaded, &stream).unwrap();
    // The drive exercises shields, takeovers and faults.
    assert!(rec.ticks.iter().any(|t| t.audit.arm.is_some()));
    assert!(rec.ticks.iter().any(|t| t.takeover));
    assert!(rec.ticks.iter().any(|t| t.input.action.steer.is_nan()));
    assert!(rec.ticks.iter().any(|t| t.audit.flags.any_input_fault()));
    assert!(rec.ticks.iter().map(|t| t.feedback.failures).sum::<u16>() > 0);
    let bytes = rec.write_to(Vec::new()).unwrap();
    let back: Recording<72> = read_recording(&bytes[..]).unwrap();
    assert_eq!(back.ticks.len(), 600);
    assert_eq!(back.config.resolve("x".as_ref()).unwrap().config, loaded.config);
    let report = back.replay().unwrap();
    assert!(report.is_exact(), "{:?}", report.mismatch);
    assert_eq!(report.ticks, 600);
}

#[test]
fn the_recorder_writes_what_it_runs() {
    let loaded = calibrated();
    let mut rec = Recorder::new(Vec::new(), &loaded).unwrap();
    for (input, takeover) in synth::drive(5, 300) {
        rec.step(&input);
        rec.feedback(takeover).unwrap();
    }
    let bytes = rec.into_inner();
    let r: Recording<72> = read_recording(&bytes[..]).unwrap();
    assert!(r.replay().unwrap().is_exact());
}

#[test]
fn a_changed_output_is_reported_at_its_tick_and_field() {
    let loaded = calibrated();
    let mut rec = record(&loaded, &synth::drive(11, 200)).unwrap();
    let k = rec.ticks.iter().position(|t| t.audit.arm.is_some()).unwrap() + 3;
    rec.ticks[k].audit.executed.accel = f32::from_bits(rec.ticks[k].audit.executed.accel.to_bits() ^ 1);
    let m = rec.replay().unwrap().mismatch.unwrap();
    assert_eq!(m.index, k);
    assert_eq!(m.field, "executed.accel");
    assert!(m.to_string().starts_with(&format!("tick {} (record {k}): `executed.accel` recorded", k + 1)), "{m}");
    // A changed input changes the outputs from that tick on.
    let mut rec = record(&loaded, &synth::drive(11, 200)).unwrap();
    rec.ticks[50].input.action = Action::new(0.9, -0.9);
    let m = rec.replay().unwrap().mismatch.unwrap();
    assert_eq!(m.index, 50);
    // A changed takeover flag changes the feedback.
    let mut rec = record(&loaded, &synth::drive(11, 200)).unwrap();
    let j = rec.ticks.iter().position(|t| t.audit.arm.is_some()).unwrap();
    rec.ticks[j].takeover = !rec.ticks[j].takeover;
    assert!(rec.replay().unwrap().mismatch.is_some());
}

#[test]
fn a_truncated_recording_keeps_its_complete_ticks() {
    let loaded = calibrated();
    let rec = record(&loaded, &synth::drive(3, 20)).unwrap();
    let bytes = rec.write_to(Vec::new()).unwrap();
    let nl: Vec<usize> = bytes.iter().enumerate().filter(|(_, b)| **b == b'\n').map(|(i, _)| i).collect();
    let cut = nl[10] + 40; // inside tick line 11
    let r: Recording<72> = read_recording(&bytes[..cut]).unwrap();
    assert_eq!(r.ticks.len(), 10);
    let tail = r.truncated_tail.as_ref().unwrap();
    assert_eq!((tail.line, tail.offset as usize), (12, nl[10] + 1));
    assert!(r.replay().unwrap().is_exact());
    // A cut inside the header is an error that says so.
    let e = read_recording::<_, 72>(&bytes[..100]).unwrap_err();
    assert!(e.to_string().contains(":1: byte 0: recording header"), "{e}");
}
