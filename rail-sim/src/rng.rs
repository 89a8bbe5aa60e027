//! The project's seeded generator family on the std side: ChaCha8 (`rand_chacha`).
//!
//! Scenes, traffic, attacks (here), training (rail-train) and synthetic data (rail-std)
//! all draw from ChaCha8 keyed by `seed_from_u64(seed)`, with a ChaCha stream id per
//! independent use, so adding a draw in one place does not shift another. ChaCha8 is a
//! fixed, specified algorithm whose output `rand_chacha` keeps value-stable, so a scene
//! seed gives the same map and traffic across dependency versions; its position is
//! cheap to save. rail-core keeps its own PCG32: it must run allocation-free in a few
//! instructions per draw on a microcontroller.

use rand_chacha::rand_core::{RngCore, SeedableRng};
pub use rand_chacha::ChaCha8Rng as Generator;

/// The generator for `seed` on stream `stream`: the one construction every crate uses.
pub fn generator(seed: u64, stream: u64) -> Generator {
    let mut g = Generator::seed_from_u64(seed);
    g.set_stream(stream);
    g
}

/// The simulator's generator: [`Generator`] with the draws the simulator needs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rng {
    g: Generator,
}

impl Rng {
    /// A generator for `seed`; `stream` separates independent uses of one seed
    /// (map, traffic, objects) so adding a draw to one does not shift the others.
    pub fn new(seed: u64, stream: u64) -> Self {
        Self { g: generator(seed, stream) }
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.g.next_u64()
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    /// Uniform integer in [0, n) (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }
    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    /// An index drawn with probability proportional to `weights` (all >= 0, sum > 0).
    pub fn weighted(&mut self, weights: &[f64]) -> usize {
        let total: f64 = weights.iter().sum();
        let mut u = self.unit() * total;
        for (i, w) in weights.iter().enumerate() {
            if u < *w {
                return i;
            }
            u -= w;
        }
        weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_and_stream_same_draws_other_stream_other_draws() {
        let draw = |seed, stream| {
            let mut r = Rng::new(seed, stream);
            [r.next_u64(), r.next_u64(), r.next_u64()]
        };
        assert_eq!(draw(7, 1), draw(7, 1));
        assert_ne!(draw(7, 1), draw(7, 2));
        assert_ne!(draw(7, 1), draw(8, 1));
    }

    #[test]
    fn stream_zero_is_the_plain_seeded_chacha8() {
        let mut a = generator(42, 0);
        let mut b = Generator::seed_from_u64(42);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
    }

    #[test]
    fn draws_stay_in_their_ranges() {
        let mut r = Rng::new(3, 9);
        let mut seen = [0u32; 5];
        for _ in 0..10_000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
            let x = r.uniform(-2.0, 3.0);
            assert!((-2.0..3.0).contains(&x));
            seen[r.below(5)] += 1;
        }
        // 2,000 expected per bin; a broken `below` (e.g. always 0) fails this.
        assert!(seen.iter().all(|&n| (1_700..2_300).contains(&n)), "{seen:?}");
        assert_eq!(r.weighted(&[0.0, 1.0, 0.0]), 1);
    }
}
