//! Training's seeded generator and its saveable state.
//!
//! The generator is the project's one std-side family, [`rail_sim::rng::Generator`]
//! (ChaCha8), built the one way [`rail_sim::rng::generator`] builds it. Every random draw in training (initial weights, exploration and reparameterisation
//! noise, replay sampling, environment resets) comes from a [`TrainRng`] built from a
//! seed, so the same seed gives the same run, and its exact position can be written into
//! a checkpoint so a resumed run draws the same numbers it would have drawn.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The RNG used everywhere in rail-train: the project's ChaCha8, portable and cheap to
/// snapshot.
pub type TrainRng = rail_sim::rng::Generator;

/// A fresh generator for `seed` (stream 0).
pub fn rng_from_seed(seed: u64) -> TrainRng {
    rail_sim::rng::generator(seed, 0)
}

/// A derived generator for a named purpose, so that adding draws in one place does not
/// shift the numbers drawn in another (e.g. network init vs. replay sampling).
pub fn rng_for(seed: u64, stream: u64) -> TrainRng {
    rail_sim::rng::generator(seed, stream)
}

/// The exact position of a [`TrainRng`]: key, stream and word position.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// The 256-bit key.
    pub seed: [u8; 32],
    /// The ChaCha stream id.
    pub stream: u64,
    /// The position in the key stream, in 32-bit words.
    pub word_pos: u128,
}

impl RngState {
    /// Snapshot of `rng`.
    pub fn of(rng: &TrainRng) -> Self {
        Self { seed: rng.get_seed(), stream: rng.get_stream(), word_pos: rng.get_word_pos() }
    }

    /// A generator at exactly this position.
    pub fn restore(&self) -> TrainRng {
        let mut r = ChaCha8Rng::from_seed(self.seed);
        r.set_stream(self.stream);
        r.set_word_pos(self.word_pos);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn restored_rng_continues_the_same_sequence() {
        let mut a = rng_for(7, 3);
        let _: [u64; 5] = core::array::from_fn(|_| a.random());
        let _: f32 = a.random(); // odd position inside a 64-bit block
        let st = RngState::of(&a);
        let mut b = st.restore();
        let xa: Vec<u32> = (0..20).map(|_| a.random()).collect();
        let xb: Vec<u32> = (0..20).map(|_| b.random()).collect();
        assert_eq!(xa, xb);
        let json = serde_json::to_string(&st).unwrap();
        assert_eq!(serde_json::from_str::<RngState>(&json).unwrap(), st);
    }

    #[test]
    fn streams_differ() {
        let a: u64 = rng_for(1, 0).random();
        let b: u64 = rng_for(1, 1).random();
        assert_ne!(a, b);
    }
}
