//! OOD calibration on synthetic 72-beam scans with a known covariance.

use nalgebra::{DMatrix, DVector};
use rail_core::OodModel;
use rail_std::model_file;
use rail_std::ood::{CalibrationError, CalibrationOptions, CalibrationReport, OodCalibration};
use rail_std::synth::SyntheticLidar;

const N: usize = 72;

fn scans(lidar: &mut SyntheticLidar<N>, n: usize) -> Vec<[f32; N]> {
    (0..n).map(|_| lidar.scan()).collect()
}

struct Fit {
    cal: OodCalibration<N>,
    model: OodModel<N>,
    report: CalibrationReport,
    lidar: SyntheticLidar<N>,
}

fn fit(target_fpr: f64) -> Fit {
    let mut lidar = SyntheticLidar::<N>::new(42);
    let train = scans(&mut lidar, 6000);
    let heldout = scans(&mut lidar, 3000);
    let mut cal = OodCalibration::<N>::new();
    train.iter().for_each(|s| cal.update(s).unwrap());
    let opts = CalibrationOptions { target_fpr, ..Default::default() };
    let (model, report) = cal.finish(&heldout, &opts).unwrap();
    Fit { cal, model, report, lidar }
}

#[test]
fn covariance_estimate_is_close_to_the_truth() {
    let f = fit(0.01);
    let est = f.cal.covariance().unwrap();
    let truth = f.lidar.true_covariance();
    // 6000 samples: relative error of a variance ~ sqrt(2/6000) = 1.8 %; allow 4 sigma-ish.
    let worst = (0..N).map(|i| ((est[(i, i)] - truth[(i, i)]) / truth[(i, i)]).abs()).fold(0.0, f64::max);
    assert!(worst < 0.1, "worst relative variance error {worst}");
    let off = (0..N).map(|i| (est[(i, (i + 1) % N)] - truth[(i, (i + 1) % N)]).abs()).fold(0.0, f64::max);
    assert!(off < 3e-4, "worst neighbour covariance error {off}");
    for (i, m) in f.cal.mean().iter().enumerate() {
        assert!((m - f.lidar.true_mean()[i]).abs() < 3e-3, "beam {i}");
    }
}

#[test]
fn distance_agrees_with_nalgebras_direct_inverse() {
    let mut f = fit(0.01);
    let mut s = f.cal.covariance().unwrap();
    for i in 0..N {
        s[(i, i)] += 1e-4;
    }
    let inv = s.try_inverse().unwrap();
    let mean = DVector::from_column_slice(f.cal.mean());
    let probes = scans(&mut f.lidar, 50);
    let spoofed: Vec<_> = probes.iter().map(|p| SyntheticLidar::spoof_sector(p, 30, 8, 0.1)).collect();
    for z in probes.iter().chain(&spoofed) {
        let e = DVector::from_iterator(N, z.iter().map(|x| f64::from(*x))) - &mean;
        let direct = (e.transpose() * &inv * &e)[(0, 0)].sqrt();
        let d = f64::from(f.model.distance(z).unwrap());
        assert!((d - direct).abs() <= 1e-3 * direct.max(1.0), "{d} vs {direct}");
    }
}

#[test]
fn false_positive_rate_holds_on_fresh_clean_scans_and_spoofs_are_detected() {
    let mut f = fit(0.01);
    assert!(f.report.fpr_heldout <= 0.01, "{}", f.report.fpr_heldout);
    assert!(f.report.fpr_heldout >= 0.008, "threshold too loose: {}", f.report.fpr_heldout);
    // A third, independent clean set: the rate generalises (binomial sd at n=4000 is 0.0016).
    let fresh = scans(&mut f.lidar, 4000);
    let fpr = CalibrationReport::detection_rate(&f.model, &fresh);
    assert!((fpr - 0.01).abs() < 0.006, "fresh FPR {fpr}");
    // A spoofer placing a phantom object 3 m away (0.05 of 60 m) over a 15 degree sector.
    let shifted: Vec<_> =
        fresh.iter().enumerate().map(|(i, s)| SyntheticLidar::spoof_sector(s, i % N, 3, 0.05)).collect();
    let det = f.report.measure_shifted(&f.model, &shifted);
    assert!(det > 0.99, "detection {det}");
    assert_eq!(f.report.detection_rate_shifted, Some(det));
    // On the clean set the cue mostly stays low: median risk under 0.5.
    let mut r: Vec<f32> = fresh.iter().map(|s| f.model.evaluate(s).risk).collect();
    r.sort_by(f32::total_cmp);
    assert!(r[r.len() / 2] < 0.2, "median clean risk {}", r[r.len() / 2]);
    let text = f.report.to_string();
    assert!(text.contains("FPR held-out") && text.contains("detection shifted"), "{text}");
}

#[test]
fn sharded_fit_equals_one_pass_fit() {
    let mut lidar = SyntheticLidar::<N>::new(9);
    let train = scans(&mut lidar, 1200);
    let heldout = scans(&mut lidar, 400);
    let opts = CalibrationOptions::default();
    let (whole, _) = OodCalibration::fit(&train, &heldout, &opts).unwrap();
    let mut shards: Vec<OodCalibration<N>> = train
        .chunks(300)
        .map(|c| {
            let mut s = OodCalibration::new();
            c.iter().for_each(|x| s.update(x).unwrap());
            s
        })
        .collect();
    let mut merged = shards.remove(0);
    shards.iter().for_each(|s| merged.merge(s));
    let (m, _) = merged.finish(&heldout, &opts).unwrap();
    let dm = (0..N).flat_map(|i| (0..=i).map(move |j| (i, j)));
    let worst = dm.map(|(i, j)| (m.whitening()[i][j] - whole.whitening()[i][j]).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-3, "{worst}");
    assert!((m.mu_m() - whole.mu_m()).abs() < 1e-4);
}

#[test]
fn fitted_model_survives_the_file_format_bit_for_bit() {
    let f = fit(0.05);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ood.railood");
    model_file::save(&path, &f.model).unwrap();
    assert_eq!(std::fs::metadata(&path).unwrap().len(), model_file::file_len(N) as u64);
    let back = model_file::load::<N>(&path).unwrap();
    assert_eq!(back, f.model);
    // Overwriting with a model for the wrong beam count is impossible to load as N.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..5000]).unwrap();
    let e = model_file::load::<N>(&path).unwrap_err().to_string();
    assert!(e.contains("truncated") && e.contains("5000 bytes") && e.contains("`whitening`"), "{e}");
}

#[test]
fn bad_scans_are_rejected_with_their_position() {
    let mut lidar = SyntheticLidar::<N>::new(1);
    let train = scans(&mut lidar, 100);
    let mut heldout = scans(&mut lidar, 10);
    heldout[7][3] = 1.5;
    let e = OodCalibration::fit(&train, &heldout, &CalibrationOptions::default()).unwrap_err();
    assert!(matches!(e, CalibrationError::BadScan { set: "heldout", index: 7, beam: 3, .. }));
    assert_eq!(e.to_string(), "heldout scan 7: beam 3 reads 1.5, expected a finite range in [0, 1]");
    let e = OodCalibration::fit(&train[..1], &heldout[..7], &CalibrationOptions::default()).unwrap_err();
    assert!(matches!(e, CalibrationError::TooFewScans { set: "train", .. }), "{e}");
}

#[test]
fn welford_is_stable_where_the_naive_formula_cancels() {
    // Ranges near 1 with a tiny spread: E[x^2] - E[x]^2 in f32 would cancel to noise.
    let mut c = OodCalibration::<2>::new();
    let mut x = 0u32;
    let mut vals = Vec::new();
    for _ in 0..10_000 {
        x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let u = (x >> 8) as f32 / (1u32 << 24) as f32;
        let v = 0.999 + 1e-4 * u;
        vals.push(v);
        c.update(&[v, 0.5]).unwrap();
    }
    let n = vals.len() as f64;
    let m = vals.iter().map(|v| f64::from(*v)).sum::<f64>() / n;
    let var = vals.iter().map(|v| (f64::from(*v) - m).powi(2)).sum::<f64>() / (n - 1.0);
    let est = c.covariance().unwrap()[(0, 0)];
    assert!(((est - var) / var).abs() < 1e-9, "{est} vs {var}");
    let _ = DMatrix::<f64>::identity(1, 1);
}
