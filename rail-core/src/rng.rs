//! A small seeded generator for the bandit's softmax sampling: PCG32 (XSH RR), needing
//! no std, no allocation and no OS entropy, with a state that fits in 16 bytes.

/// PCG32 random number generator (O'Neill 2014, `pcg32` / XSH RR 64/32).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pcg32 {
    state: u64,
    inc: u64,
}

const MUL: u64 = 6_364_136_223_846_793_005;

impl Pcg32 {
    /// A generator from a seed and a stream id; the same pair gives the same sequence.
    pub const fn new(seed: u64, stream: u64) -> Self {
        let inc = (stream << 1) | 1;
        let mut s = Self { state: 0, inc };
        s.state = s.state.wrapping_mul(MUL).wrapping_add(s.inc);
        s.state = s.state.wrapping_add(seed);
        s.state = s.state.wrapping_mul(MUL).wrapping_add(s.inc);
        s
    }

    /// Whether the generator has the odd increment every stream of [`Pcg32::new`] has
    /// (an even one shortens the period; only a corrupted state has it).
    pub const fn is_valid(&self) -> bool {
        self.inc & 1 == 1
    }

    /// The next 32 random bits.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(MUL).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// A uniform float in `[0, 1)` with 24 random bits.
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_reference_pcg32_sequence() {
        // Reference values of pcg32_random_r seeded with pcg32_srandom_r(42, 54)
        // (pcg-c-basic demo output).
        let mut r = Pcg32::new(42, 54);
        let want = [0xa15c_02b7u32, 0x7b47_f409, 0xba1d_3330, 0x83d2_f293, 0xbfa4_784b, 0xcbed_606e];
        for w in want {
            assert_eq!(r.next_u32(), w);
        }
    }

    #[test]
    fn floats_are_in_unit_interval_and_spread() {
        let mut r = Pcg32::new(7, 0);
        let mut sum = 0.0f64;
        for _ in 0..10_000 {
            let x = r.next_f32();
            assert!((0.0..1.0).contains(&x));
            sum += x as f64;
        }
        assert!((sum / 10_000.0 - 0.5).abs() < 0.02);
    }
}
