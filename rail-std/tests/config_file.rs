//! TOML configuration files: defaults, round trips, and errors that say where and why.
#![allow(clippy::field_reassign_with_default, clippy::needless_range_loop)]

use rail_core::{RailConfig, StandardShields};
use rail_std::config::{self, ConfigFile, ConfigFileError, OodSection};
use rail_std::model_file;
use std::path::{Path, PathBuf};

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn err(text: &str) -> ConfigFileError {
    let dir = tempfile::tempdir().unwrap();
    config::load(write(dir.path(), "rail.toml", text)).unwrap_err()
}

#[test]
fn the_empty_file_and_the_default_file_are_rail_cores_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let empty = config::load(write(dir.path(), "empty.toml", "")).unwrap();
    assert_eq!(empty.config, RailConfig::<72>::default());
    assert_eq!(empty.shields, StandardShields::default());
    let p = dir.path().join("default.toml");
    config::save(&p, &ConfigFile::<72>::default()).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    let back = config::load(&p).unwrap();
    assert_eq!(back.config, RailConfig::<72>::default(), "{text}");
    assert_eq!(back.file, ConfigFile::default());
    // rail-core's own fields appear as themselves, the file's keys beside them.
    for key in [
        "version = 1",
        "beams = 72",
        "ema_beta = 0.5",
        "[weights]",
        "ttc = 0.4",
        "[curvature]",
        "[ttc]",
        "[ood.isotropic]",
        "theta0 = [",
        "[[bandit.arms]]",
        "[shields.steering_guard]",
        "[shields.speed_cap]",
    ] {
        assert!(text.contains(key), "{key}: {text}");
    }
    assert!(
        text.contains("[bandit]") && text.contains("horizon = 20") && text.contains("shield = \"brake_bias\""),
        "{text}"
    );
}

#[test]
fn every_field_round_trips() {
    let mut c = RailConfig::<72>::default();
    c.weights = [0.25, 0.5, 0.25];
    c.authority.tau = 0.21;
    c.authority.full = 0.55;
    c.ema_beta = 0.7;
    c.alpha_rate = 0.1;
    c.curvature.gain = 3.3;
    c.curvature.yaw_rate_max = 2.5;
    c.ttc.tau = 1.7;
    c.ttc.closing_speed_max = 80.0;
    c.bandit.horizon = 33;
    c.bandit.seed = 123_456_789;
    c.bandit.learning_rate = 0.05;
    c.bandit.temperature_decay = 0.99;
    c.bandit.arms[4].gain = 0.8;
    c.bandit.theta0[7] = [0.1, -0.2, 1.5];
    let mut shields = StandardShields::default();
    shields.speed_cap.v_high = 20.0;
    shields.steering_guard.wheelbase = 2.9;
    let file = ConfigFile::from_config(&c, &shields, OodSection::rail_default());
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rail.toml");
    config::save(&p, &file).unwrap();
    let back = config::load(&p).unwrap();
    assert_eq!(back.config, c);
    assert_eq!(back.shields, shields);
}

#[test]
fn ood_model_comes_from_a_file_relative_to_the_config() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = [[0.0f32; 72]; 72];
    for (i, r) in w.iter_mut().enumerate() {
        r[i] = 10.0 + i as f32 / 100.0;
    }
    let m = rail_core::OodModel::<72>::new([0.6; 72], w, 8.5, 0.7).unwrap();
    model_file::save(dir.path().join("lidar.railood"), &m).unwrap();
    let p = write(dir.path(), "rail.toml", "[ood]\nmodel = \"lidar.railood\"\nrange_tolerance = 0.01\n");
    let loaded = config::load(&p).unwrap();
    assert_eq!(loaded.config.ood, m.clone().with_range_tolerance(0.01).unwrap());
    // Inline form, as recordings use it, gives the same model.
    let mut f = ConfigFile::<72>::default();
    f.ood = OodSection::inline(&m);
    let q = dir.path().join("inline.toml");
    config::save(&q, &f).unwrap();
    assert_eq!(config::load(&q).unwrap().config.ood, m);
    // A broken model file: the error names the config, the key and the model file's problem.
    let bytes = std::fs::read(dir.path().join("lidar.railood")).unwrap();
    std::fs::write(dir.path().join("lidar.railood"), &bytes[..20]).unwrap();
    let e = config::load(&p).unwrap_err();
    let s = e.to_string();
    assert!(s.contains("rail.toml:2: `ood.model`") && s.contains("lidar.railood") && s.contains("`delta_m`"), "{s}");
    assert_eq!(e.key(), Some("ood.model"));
}

#[test]
fn invalid_values_name_the_key_the_line_and_the_reason() {
    let cases: &[(&str, &str, usize, &str)] = &[
        ("[weights]\ncurvature = 0.5\nttc = 0.5\nood = 0.5\n", "weights", 1, "summing to 1 (within 1e-4) (they sum to 1.5)"),
        ("[authority]\ntau = 1.2\n", "authority.tau", 2, "must be in [0, 1)"),
        ("[authority]\ntau = 0.3\nfull = 0.8\n", "authority.full", 3, "largest reachable IRS"),
        ("[authority]\nfull = 0.2\n", "authority.full", 2, "greater than `authority.tau`"),
        ("ema_beta = 0.0\n", "ema_beta", 1, "must be in (0, 1]"),
        ("\n\n[curvature]\nkappa_max = -1.0\n", "curvature.kappa_max", 4, "must be finite and > 0"),
        ("[curvature]\nspeed_max = 1.0\n", "curvature.speed_max", 2, "greater than `curvature.v_floor`"),
        ("[ttc]\ntau = inf\n", "ttc.tau", 2, "must be finite and > 0"),
        ("[bandit]\nseed = 1\nhorizon = 100\n", "bandit.horizon", 3, "(D = 64)"),
        ("[bandit]\ntemperature_min = 0.0\n", "bandit.temperature_min", 2, "at least 0.001"),
        ("[shields.speed_cap]\nv_low = 30.0\n", "shields.speed_cap.v_high", 1, "at least `shields.speed_cap.v_low`"),
        ("[shields.steering_guard]\nwheelbase = 0.0\n", "shields.steering_guard.wheelbase", 2, "must be finite and > 0"),
        ("[ood]\nisotropic = { mean = 0.5, std = 0.0 }\n", "ood.isotropic.std", 2, "must be finite and > 0"),
        ("[bandit]\ntheta0 = [[9.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]\n", "bandit.theta0[0]", 2, "every |entry| <= `bandit.theta_max`"),
        ("[ood]\nisotropic = { mean = 0.5, std = 0.1 }\nmodel = \"x\"\n", "ood", 1, "only one of"),
        ("[ood]\nrange_tolerance = 0.9\n", "ood.range_tolerance", 2, "[0, 0.5]"),
        ("beams = 64\n", "beams", 1, "built for 72 beams"),
        ("version = 2\n", "version", 1, "reads version 1"),
    ];
    for (text, key, line, why) in cases {
        let e = err(text);
        let s = e.to_string();
        assert!(matches!(e, ConfigFileError::Invalid { .. }), "{text}: {e:?}");
        assert_eq!(e.key(), Some(*key), "{text}: {s}");
        assert_eq!(e.line(), Some(*line), "{text}: {s}");
        assert!(s.contains(why) && s.contains("rail.toml:"), "{text}: {s}");
    }
}

#[test]
fn arm_errors_point_at_the_arm() {
    let mut text = String::from("[bandit]\nhorizon = 20\n");
    for k in 0..9 {
        let gain = if k == 4 { 1.5 } else { 0.5 };
        text += &format!("\n[[bandit.arms]]\nshield = {}\ngain = {gain}\n", k / 3);
    }
    let e = err(&text);
    assert_eq!(e.key(), Some("bandit.arms[4].gain"), "{e}");
    assert_eq!(e.line(), Some(3 + 4 * 4 + 3), "{e}");
    let e = err("[[bandit.arms]]\nshield = \"brake_bias\"\ngain = 0.5\n");
    assert_eq!(e.key(), Some("bandit.arms"));
    assert!(e.to_string().contains("expected an array of 9 elements"), "{e}");
    let mut text = String::from("[bandit]\n");
    for k in 0..9 {
        text += &format!("\n[[bandit.arms]]\nshield = {}\ngain = 0.5\n", if k == 2 { 5 } else { 0 });
    }
    let e = err(&text);
    assert_eq!(e.key(), Some("bandit.arms[2].shield"), "{e}");
    assert!(e.to_string().contains("the index of a shield of the set"), "{e}");
    let e = err("[[bandit.arms]]\nshield = \"wheel\"\ngain = 0.5\n");
    assert!(matches!(e, ConfigFileError::Parse { .. }), "{e:?}");
    assert_eq!(e.key(), Some("bandit.arms[0].shield"), "{e}");
    assert!(e.to_string().contains("steering_guard"), "{e}");
}

#[test]
fn malformed_files_say_where() {
    // Unknown key (a typo): rejected, not ignored.
    let e = err("[bandit]\nhorizn = 30\n");
    let s = e.to_string();
    assert!(matches!(e, ConfigFileError::Parse { .. }), "{e:?}");
    assert!(s.contains("rail.toml:2") && s.contains("horizn") && s.contains("horizon"), "{s}");
    // Wrong type.
    let e = err("[authority]\ntau = \"high\"\n");
    assert_eq!(e.key(), Some("authority.tau"), "{e}");
    assert_eq!(e.line(), Some(2), "{e}");
    // Syntax error and a file truncated mid-table header / mid-value.
    let e = err("ema_beta = 0.5\n[bandit\nhorizon = 3\n");
    assert_eq!(e.line(), Some(2), "{e}");
    let e = err("[authority]\ntau = \n");
    assert!(matches!(e, ConfigFileError::Parse { line: Some(2), .. }), "{e:?}");
    let e = err("[shields.speed_cap]\nk_p = 0.25\nv_high = [1.0, \n");
    assert!(matches!(e, ConfigFileError::Parse { line: Some(3), .. }), "{e:?}");
    // Negative seed does not fit a u64.
    let e = err("[bandit]\nseed = -1\n");
    assert_eq!(e.key(), Some("bandit.seed"), "{e}");
    // Missing file.
    let e = err("ema_betta = 0.5\n");
    let s = e.to_string();
    assert!(s.contains("rail.toml:1") && s.contains("ema_betta") && s.contains("`ema_beta`"), "{s}");
    assert!(s.contains("`shields`"), "the file's own keys are offered too: {s}");
    let e = err("[weights]\nlidar = 0.5\n");
    assert!(e.to_string().contains("rail.toml:2") && e.to_string().contains("lidar"), "{e}");
    let e = config::load("/nonexistent/rail.toml").unwrap_err();
    assert!(e.to_string().starts_with("/nonexistent/rail.toml: "), "{e}");
}

#[test]
fn a_truncated_file_is_an_error_unless_cut_at_a_line_end() {
    let text = ConfigFile::<72>::default().to_toml().unwrap();
    let dir = tempfile::tempdir().unwrap();
    for cut in 1..text.len() {
        let p = write(dir.path(), "cut.toml", &text[..cut]);
        let r = config::load(&p);
        if text.as_bytes()[cut - 1] != b'\n' {
            let e = r.unwrap_err();
            let line = text[..cut].lines().count();
            assert_eq!(e.line(), Some(line), "cut at {cut}: {e}");
            assert!(e.to_string().contains("may be truncated"), "cut at {cut}: {e}");
        } else if let Ok(l) = r {
            // A cut between lines is a shorter valid file: the missing keys are defaults.
            assert_eq!(l.config, RailConfig::<72>::default(), "cut at {cut}");
        }
    }
    let e = err("[authority]\ntau = 0.3");
    assert!(matches!(e, ConfigFileError::Parse { line: Some(2), column: Some(10), .. }), "{e:?}");
}

#[test]
fn a_failed_save_keeps_the_existing_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rail.toml");
    config::save(&p, &ConfigFile::<72>::default()).unwrap();
    let before = std::fs::read(&p).unwrap();
    // A path whose parent is a file cannot be written: the error names it.
    let bad = p.join("x.toml");
    let e = config::save(&bad, &ConfigFile::<72>::default()).unwrap_err();
    assert!(e.to_string().contains("rail.toml/x.toml"), "{e}");
    assert_eq!(std::fs::read(&p).unwrap(), before);
}

/// Dotted paths of every leaf of a JSON value (array elements are leaves).
fn leaves(v: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
    match v.as_object() {
        Some(map) => {
            for (k, v) in map {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                leaves(v, &key, out);
            }
        }
        None => out.push(prefix.to_string()),
    }
}

#[test]
fn the_file_is_rail_cores_serde_form_plus_the_files_own_keys() {
    // Every key of the default file is a field of rail-core's types (or one of the
    // file's four), and every field of rail-core's form is in the file: a field added
    // to rail-core appears in the file with no edit here.
    let text = ConfigFile::default().to_toml().unwrap();
    let file: toml::Table = toml::from_str(&text).unwrap();
    let mut in_file = Vec::new();
    leaves(&serde_json::to_value(&file).unwrap(), "", &mut in_file);
    let mut want = Vec::new();
    leaves(&serde_json::to_value(RailConfig::<72>::default()).unwrap(), "", &mut want);
    leaves(&serde_json::json!({ "shields": StandardShields::default() }), "", &mut want);
    want.extend(["version", "beams", "ood.isotropic.mean", "ood.isotropic.std"].map(String::from));
    in_file.sort();
    want.sort();
    assert_eq!(in_file, want);
}
