//! The whitening-factor Mahalanobis distance against nalgebra's direct inverse.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use rail_core::OodModel;

const N: usize = 12;

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    #[test]
    fn whitened_distance_matches_inverse(a in prop::collection::vec(-1.0f64..1.0, N * N),
                                         mean in prop::array::uniform12(0.2f32..0.8),
                                         z in prop::array::uniform12(0.0f32..=1.0)) {
        // Sigma = A A^T / N + 0.05 I: symmetric positive definite.
        let a = DMatrix::from_row_slice(N, N, &a);
        let sigma = &a * a.transpose() / N as f64 + DMatrix::identity(N, N) * 0.05;
        let l = sigma.clone().cholesky().unwrap().l();
        let w = l.try_inverse().unwrap();
        let mut rows = [[0.0f32; N]; N];
        for i in 0..N { for j in 0..=i { rows[i][j] = w[(i, j)] as f32; } }
        let model = OodModel::<N>::new(mean, rows, 3.0, 1.0).unwrap();
        let e = DVector::from_iterator(N, z.iter().zip(&mean).map(|(z, m)| (*z - *m) as f64));
        let want = (e.transpose() * sigma.try_inverse().unwrap() * &e)[(0, 0)].sqrt();
        let got = model.distance(&z).unwrap() as f64;
        prop_assert!((got - want).abs() <= 1e-3 * want.max(1.0), "{got} vs {want}");
        for i in 0..N { for j in 0..N {
            let expect = if j <= i { rows[i][j] } else { 0.0 };
            prop_assert_eq!(model.whitening_at(i, j), expect);
            prop_assert_eq!(model.whitening()[i][j], expect);
        } }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]
    /// Row and column layouts sum every term in the same order: bit-identical distances,
    /// so the host (columns) and the Cortex-M build (rows) agree.
    #[test]
    fn both_layouts_agree_bit_for_bit(w in prop::collection::vec(-2.0f32..2.0, 72 * 72),
                                      z in prop::collection::vec(0.0f32..=1.0, 72)) {
        let mut rows = [[0.0f32; 72]; 72];
        for i in 0..72 { for j in 0..=i { rows[i][j] = if i == j { w[i * 72 + j].abs() + 0.1 } else { w[i * 72 + j] }; } }
        let a = OodModel::<72>::new([0.5; 72], rows, 8.0, 2.0).unwrap();
        let b = a.clone().with_other_layout();
        let z: [f32; 72] = z.try_into().unwrap();
        prop_assert_eq!(a.distance(&z).unwrap().to_bits(), b.distance(&z).unwrap().to_bits());
        prop_assert_eq!(a.whitening(), b.whitening());
    }
}
