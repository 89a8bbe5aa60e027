//! Audit logs: bit-exact round trips (non-finite actions included), torn tails,
//! malformed lines, and append safety.

use rail_core::{AuditRecord, Rail, RailConfig};
use rail_std::audit::{read_log, read_log_file, repair_torn_tail, AuditWriter, LogError, LogFormat, ReadMode};
use rail_std::float::same_bits;
use rail_std::replay::first_difference;
use rail_std::synth;

fn drive_records(ticks: usize) -> Vec<AuditRecord<9>> {
    let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
    synth::drive(11, ticks)
        .iter()
        .map(|(input, takeover)| {
            let out = rail.step(input);
            rail.feedback(*takeover);
            out.audit
        })
        .collect()
}

fn encode(records: &[AuditRecord<9>], format: LogFormat) -> Vec<u8> {
    let mut w = AuditWriter::<_, 9>::new(Vec::new(), format).unwrap();
    records.iter().for_each(|r| w.write(r).unwrap());
    w.into_inner()
}

fn assert_same(a: &[AuditRecord<9>], b: &[AuditRecord<9>]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(first_difference(x, y), None, "tick {}", x.tick);
    }
}

#[test]
fn both_formats_round_trip_bit_for_bit_including_non_finite_actions() {
    let recs = drive_records(800);
    let nan_actions = recs.iter().filter(|r| r.action.steer.is_nan()).count();
    assert!(nan_actions >= 5, "the drive should contain NaN policy actions");
    assert!(recs.iter().any(|r| r.arm.is_some()) && recs.iter().any(|r| r.human_override()));
    for format in [LogFormat::JsonLines, LogFormat::Csv] {
        let bytes = encode(&recs, format);
        let back = read_log::<_, 9>(&bytes[..], format, ReadMode::Strict).unwrap();
        assert_eq!(back.truncated_tail, None);
        assert_same(&recs, &back.records);
        let n_nan = back.records.iter().filter(|r| r.action.steer.is_nan()).count();
        assert_eq!(n_nan, nan_actions, "{format:?}");
    }
    let json = encode(&recs[..1], LogFormat::JsonLines);
    let line = String::from_utf8(json).unwrap();
    assert!(line.starts_with("{\"tick\":1,\"cues\":[") && line.ends_with("}\n"), "{line}");
}

#[test]
fn infinities_and_negative_zero_survive() {
    let mut r = drive_records(1)[0];
    r.action.steer = f32::INFINITY;
    r.action.accel = f32::NEG_INFINITY;
    r.scores[3] = -0.0;
    for format in [LogFormat::JsonLines, LogFormat::Csv] {
        let bytes = encode(&[r], format);
        let back = read_log::<_, 9>(&bytes[..], format, ReadMode::Strict).unwrap().records[0];
        assert_eq!(back.action.steer, f32::INFINITY);
        assert_eq!(back.action.accel, f32::NEG_INFINITY);
        assert!(same_bits(back.scores[3], -0.0) && !same_bits(back.scores[3], 0.0));
    }
    let text = String::from_utf8(encode(&[r], LogFormat::JsonLines)).unwrap();
    assert!(text.contains("\"action\":{\"steer\":\"inf\",\"accel\":\"-inf\"}"), "{text}");
}

#[test]
fn a_log_cut_at_any_byte_keeps_every_complete_record_and_says_where_the_tail_is() {
    let recs = drive_records(6);
    for format in [LogFormat::JsonLines, LogFormat::Csv] {
        let bytes = encode(&recs, format);
        let starts: Vec<usize> = std::iter::once(0)
            .chain(bytes.iter().enumerate().filter(|(_, b)| **b == b'\n').map(|(i, _)| i + 1))
            .collect();
        for cut in 0..=bytes.len() {
            let got = read_log::<_, 9>(&bytes[..cut], format, ReadMode::Strict)
                .unwrap_or_else(|e| panic!("{format:?} cut at {cut}: {e}"));
            // Complete lines before the cut (a CSV header is not a record).
            let complete = starts.iter().filter(|s| **s <= cut && **s > 0).count();
            let header = usize::from(format == LogFormat::Csv);
            let whole = complete.saturating_sub(header);
            let at_line_end = starts.contains(&cut);
            // A final line cut exactly before its newline is still a whole record.
            assert!(
                got.records.len() == whole || (!at_line_end && got.records.len() == whole + 1),
                "{format:?} cut {cut}"
            );
            assert_same(&recs[..got.records.len()], &got.records);
            match &got.truncated_tail {
                Some(t) => {
                    assert!(!at_line_end, "{format:?} cut {cut}");
                    let start = *starts.iter().filter(|s| **s <= cut).max().unwrap();
                    assert_eq!(t.offset as usize, start, "{format:?} cut {cut}");
                    assert_eq!(t.line as usize, complete + 1);
                    assert_eq!(t.bytes as usize, cut - start);
                }
                None => assert!(at_line_end || got.records.len() == whole + 1, "{format:?} cut {cut}"),
            }
        }
    }
}

#[test]
fn a_malformed_line_in_the_middle_is_an_error_naming_line_and_byte() {
    let recs = drive_records(5);
    for format in [LogFormat::JsonLines, LogFormat::Csv] {
        let mut bytes = encode(&recs, format);
        // Corrupt the third record's line.
        let nl: Vec<usize> = bytes.iter().enumerate().filter(|(_, b)| **b == b'\n').map(|(i, _)| i).collect();
        let header = usize::from(format == LogFormat::Csv);
        let start = nl[1 + header] + 1;
        bytes[start + 3] = b'#';
        match read_log::<_, 9>(&bytes[..], format, ReadMode::Strict) {
            Err(LogError::Malformed { line, offset, records_before, .. }) => {
                assert_eq!(line as usize, 3 + header);
                assert_eq!(offset as usize, start);
                assert_eq!(records_before, 2);
            }
            other => panic!("{format:?}: {other:?}"),
        }
        let lenient = read_log::<_, 9>(&bytes[..], format, ReadMode::SkipMalformed).unwrap();
        assert_eq!(lenient.records.len(), 4);
        assert_eq!(lenient.skipped.len(), 1);
        assert_eq!(lenient.skipped[0].0 as usize, 3 + header);
    }
    let e = read_log::<_, 9>(&b"{\"tick\":1}\n"[..], LogFormat::JsonLines, ReadMode::Strict).unwrap_err();
    assert!(e.to_string().starts_with("<stream>:1: byte 0: missing field"), "{e}");
    let e = read_log::<_, 9>(&b"tick,irs\n"[..], LogFormat::Csv, ReadMode::Strict).unwrap_err();
    assert!(matches!(e, LogError::Header { .. }), "{e}");
    let e =
        read_log::<_, 4>(&encode(&recs, LogFormat::JsonLines)[..], LogFormat::JsonLines, ReadMode::Strict).unwrap_err();
    assert!(e.to_string().contains("`scores` has 9 values, expected 4"), "{e}");
}

#[test]
fn files_are_never_overwritten_and_torn_tails_are_never_appended_to() {
    let recs = drive_records(10);
    let dir = tempfile::tempdir().unwrap();
    for name in ["audit.jsonl", "audit.csv"] {
        let p = dir.path().join(name);
        let mut w = AuditWriter::<_, 9>::create(&p).unwrap();
        recs[..6].iter().for_each(|r| w.write(r).unwrap());
        w.sync().unwrap();
        drop(w);
        assert!(matches!(AuditWriter::<_, 9>::create(&p), Err(LogError::Io { .. })), "create must not clobber");
        let mut w = AuditWriter::<_, 9>::append(&p).unwrap();
        recs[6..].iter().for_each(|r| w.write(r).unwrap());
        drop(w);
        let all = read_log_file::<9>(&p, ReadMode::Strict).unwrap();
        assert_same(&recs, &all.records);
        // Simulate a crash mid-write: a torn tail.
        let mut bytes = std::fs::read(&p).unwrap();
        let keep = bytes.len();
        bytes.extend_from_slice(b"{\"tick\":11,\"cu");
        std::fs::write(&p, &bytes).unwrap();
        let got = read_log_file::<9>(&p, ReadMode::Strict).unwrap();
        assert_eq!(got.records.len(), 10);
        let tail = got.truncated_tail.unwrap();
        assert_eq!(tail.offset as usize, keep);
        assert!(tail.to_string().starts_with(&format!("line {} (byte {keep}, 14 bytes) is truncated", tail.line)));
        match AuditWriter::<_, 9>::append(&p) {
            Err(LogError::TornTail { offset, .. }) => assert_eq!(offset as usize, keep),
            other => panic!("{other:?}"),
        }
        assert_eq!(repair_torn_tail(&p).unwrap(), 14);
        assert_eq!(std::fs::metadata(&p).unwrap().len() as usize, keep);
        assert!(AuditWriter::<_, 9>::append(&p).is_ok());
    }
    // Appending CSV with another arm count is refused by the header check.
    let p = dir.path().join("audit.csv");
    assert!(matches!(AuditWriter::<_, 4>::append(&p), Err(LogError::Header { .. })));
}
