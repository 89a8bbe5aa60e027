//! Fixed-size inference of a trained SAC actor, so the whole RAIL agent (policy and
//! safety layer) runs on the ECU: no heap, no panics, fixed memory, a fixed order of
//! operations.
//!
//! [`Actor`] is the deterministic part of rail-train's tanh-Gaussian actor: two hidden
//! ReLU layers and the mean head, `a = tanh(W3 relu(W2 relu(W1 x + b1) + b2) + b3)` (the
//! log-std head is only needed to explore while training). Weights are row-major
//! `[out][in]` arrays, so each output is one dot product over a contiguous row, summed
//! left to right in plain multiplies and adds (never fused), and `tanh` is libm's: the
//! same weights and inputs give the same bits on the host and on a Cortex-M.
//!
//! A non-finite observation gives a non-finite action (the ReLU is written so NaN passes
//! through instead of being hidden as 0); the controller flags such an action and uses
//! the shield's instead (the controller's invariant 5 in ARCHITECTURE.md).
//!
//! Size: `4 (IN H + H + H H + H + OUT H + OUT)` bytes; for `IN = 3`, `H = 256`, `OUT = 1`
//! that is ~266 KiB, so on a host build it in place (`Box::new(Actor::ZERO)` then
//! [`Actor::load`]) rather than on a small stack. One [`Actor::act`] keeps two `[f32; H]`
//! buffers on the stack (2 KiB at `H = 256`).

use crate::Action;

/// A trained actor with `IN` inputs, two hidden layers of width `H` and `OUT` outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Actor<const IN: usize, const H: usize, const OUT: usize> {
    /// First layer, row `j` = weights into hidden unit `j`.
    pub w1: [[f32; IN]; H],
    /// First-layer biases.
    pub b1: [f32; H],
    /// Second layer, `[out][in]`.
    pub w2: [[f32; H]; H],
    /// Second-layer biases.
    pub b2: [f32; H],
    /// Mean head, `[out][in]`.
    pub w3: [[f32; H]; OUT],
    /// Mean-head biases.
    pub b3: [f32; OUT],
}

/// Why weights were refused by [`Actor::load`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MlpError {
    /// A weight or bias slice has the wrong length.
    Shape {
        /// Which tensor: 0..=5 for `w1, b1, w2, b2, w3, b3`.
        tensor: u8,
        /// Expected number of values.
        expected: usize,
        /// Number of values given.
        got: usize,
    },
    /// A weight or bias is NaN or infinite.
    NonFinite {
        /// Which tensor: 0..=5 for `w1, b1, w2, b2, w3, b3`.
        tensor: u8,
    },
}

impl core::fmt::Display for MlpError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        const NAMES: [&str; 6] = ["w1", "b1", "w2", "b2", "w3", "b3"];
        let name = |t: u8| NAMES.get(t as usize).copied().unwrap_or("?");
        match *self {
            MlpError::Shape { tensor, expected, got } => {
                write!(f, "actor tensor {} has {got} values, expected {expected}", name(tensor))
            }
            MlpError::NonFinite { tensor } => {
                write!(f, "actor tensor {} has a non-finite value", name(tensor))
            }
        }
    }
}

/// `b + sum_i w_i x_i`, left to right.
#[inline]
fn dot(w: &[f32], x: &[f32], b: f32) -> f32 {
    w.iter().zip(x).fold(b, |acc, (&w, &x)| acc + w * x)
}

/// ReLU that lets NaN through (a plain `max(v, 0)` would turn NaN into 0).
#[inline]
fn relu(v: f32) -> f32 {
    if v < 0.0 {
        0.0
    } else {
        v
    }
}

/// Copy `src` into the rows of `dst` after checking its length and values.
fn fill_rows<const N: usize>(dst: &mut [[f32; N]], src: &[f32], tensor: u8) -> Result<(), MlpError> {
    let expected = dst.len() * N;
    if src.len() != expected {
        return Err(MlpError::Shape { tensor, expected, got: src.len() });
    }
    if !src.iter().all(|v| v.is_finite()) {
        return Err(MlpError::NonFinite { tensor });
    }
    for (row, chunk) in dst.iter_mut().zip(src.chunks_exact(N.max(1))) {
        for (d, &s) in row.iter_mut().zip(chunk) {
            *d = s;
        }
    }
    Ok(())
}

impl<const IN: usize, const H: usize, const OUT: usize> Actor<IN, H, OUT> {
    /// All weights zero (the action is `tanh(0) = 0` everywhere).
    pub const ZERO: Self =
        Self { w1: [[0.0; IN]; H], b1: [0.0; H], w2: [[0.0; H]; H], b2: [0.0; H], w3: [[0.0; H]; OUT], b3: [0.0; OUT] };

    /// Replace every weight from row-major `[out][in]` slices, in place (no large value
    /// on the stack). Checks all six first and changes nothing when one is refused.
    pub fn load(
        &mut self,
        w1: &[f32],
        b1: &[f32],
        w2: &[f32],
        b2: &[f32],
        w3: &[f32],
        b3: &[f32],
    ) -> Result<(), MlpError> {
        let checks: [(&[f32], usize); 6] = [(w1, IN * H), (b1, H), (w2, H * H), (b2, H), (w3, H * OUT), (b3, OUT)];
        for (t, (s, n)) in checks.iter().enumerate() {
            if s.len() != *n {
                return Err(MlpError::Shape { tensor: t as u8, expected: *n, got: s.len() });
            }
            if !s.iter().all(|v| v.is_finite()) {
                return Err(MlpError::NonFinite { tensor: t as u8 });
            }
        }
        fill_rows(&mut self.w1, w1, 0)?;
        fill_rows(core::slice::from_mut(&mut self.b1), b1, 1)?;
        fill_rows(&mut self.w2, w2, 2)?;
        fill_rows(core::slice::from_mut(&mut self.b2), b2, 3)?;
        fill_rows(&mut self.w3, w3, 4)?;
        fill_rows(core::slice::from_mut(&mut self.b3), b3, 5)?;
        Ok(())
    }

    /// Whether every weight is finite.
    pub fn is_finite(&self) -> bool {
        let rows = |m: &[[f32; IN]]| m.iter().flatten().all(|v| v.is_finite());
        rows(&self.w1)
            && self.w2.iter().flatten().chain(self.w3.iter().flatten()).all(|v| v.is_finite())
            && self.b1.iter().chain(&self.b2).chain(&self.b3).all(|v| v.is_finite())
    }

    /// The pre-`tanh` mean of the policy for `obs`.
    pub fn mean(&self, obs: &[f32; IN]) -> [f32; OUT] {
        let mut h1 = [0.0f32; H];
        for ((h, w), &b) in h1.iter_mut().zip(&self.w1).zip(&self.b1) {
            *h = relu(dot(w, obs, b));
        }
        let mut h2 = [0.0f32; H];
        for ((h, w), &b) in h2.iter_mut().zip(&self.w2).zip(&self.b2) {
            *h = relu(dot(w, &h1, b));
        }
        let mut out = [0.0f32; OUT];
        for ((o, w), &b) in out.iter_mut().zip(&self.w3).zip(&self.b3) {
            *o = dot(w, &h2, b);
        }
        out
    }

    /// The deterministic action `tanh(mean)` for `obs`, each component in `[-1, 1]`
    /// for finite inputs.
    pub fn act(&self, obs: &[f32; IN]) -> [f32; OUT] {
        let mut a = self.mean(obs);
        for v in a.iter_mut() {
            *v = libm::tanhf(*v);
        }
        a
    }
}

impl<const IN: usize, const H: usize> Actor<IN, H, 2> {
    /// The action as a two-channel [`Action`] (output 0 = steer, 1 = accel, rail-sim's
    /// order).
    pub fn action(&self, obs: &[f32; IN]) -> Action {
        let [steer, accel] = self.act(obs);
        Action { steer, accel }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2 inputs, 2 hidden, 1 output, hand-checked.
    fn tiny() -> Actor<2, 2, 1> {
        let mut a = Actor::<2, 2, 1>::ZERO;
        a.load(&[1.0, 2.0, -1.0, 0.5], &[0.0, 0.25], &[1.0, 0.0, 0.5, -1.0], &[0.0, 0.0], &[0.5, 1.0], &[-0.25])
            .unwrap();
        a
    }

    #[test]
    fn matches_hand_computation() {
        let a = tiny();
        // h1 = relu([1 + 2*0.5, -1 + 0.25 + 0.25]) = [2, 0]
        // h2 = relu([2, 1]) = [2, 1]; mean = 1 + 1 - 0.25 = 1.75
        let x = [1.0, 0.5];
        assert_eq!(a.mean(&x), [1.75]);
        assert_eq!(a.act(&x), [libm::tanhf(1.75)]);
        // h1 = relu([-1 - 2, 1 - 0.5 + 0.25]) = [0, 0.75]; h2 = relu([0, -0.75]) = [0, 0]
        assert_eq!(a.mean(&[-1.0, -1.0]), [-0.25]);
    }

    #[test]
    fn nan_observation_gives_a_non_finite_action() {
        let a = tiny();
        assert!(a.act(&[f32::NAN, 0.0])[0].is_nan());
        let big = a.act(&[1e30, 1e30]);
        assert!(big[0].abs() <= 1.0);
    }

    #[test]
    fn load_refuses_bad_shapes_and_values_without_changing_anything() {
        let mut a = tiny();
        let before = a.clone();
        let e = a.load(&[1.0; 3], &[0.0; 2], &[0.0; 4], &[0.0; 2], &[0.0; 2], &[0.0]).unwrap_err();
        assert_eq!(e, MlpError::Shape { tensor: 0, expected: 4, got: 3 });
        let e = a.load(&[1.0; 4], &[0.0; 2], &[0.0; 4], &[0.0; 2], &[f32::INFINITY, 0.0], &[0.0]).unwrap_err();
        assert_eq!(e, MlpError::NonFinite { tensor: 4 });
        assert_eq!(a, before);
        assert!(a.is_finite());
    }

    #[test]
    fn two_outputs_map_to_steer_and_accel() {
        let mut a = Actor::<1, 1, 2>::ZERO;
        a.load(&[1.0], &[0.0], &[1.0], &[0.0], &[1.0, -1.0], &[0.0, 0.0]).unwrap();
        let act = a.action(&[0.5]);
        assert_eq!(act, Action { steer: libm::tanhf(0.5), accel: libm::tanhf(-0.5) });
    }
}
