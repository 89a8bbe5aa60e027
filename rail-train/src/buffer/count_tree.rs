//! A Fenwick tree over one bit per replay slot (is it a human row?): set a bit, count
//! the ones, and find the `k`-th one or the `k`-th zero, each in `O(log n)`. It lets the
//! replay draw uniformly from the human rows or from the agent rows alone, and it is a
//! function of the bits only, so a buffer rebuilt from a checkpoint samples the same.

/// See the module docs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CountTree {
    /// 1-based Fenwick array, `tree[i]` counts the ones in `(i - lowbit(i), i]`.
    tree: Vec<u32>,
    bits: Vec<bool>,
    ones: u32,
    top: usize,
}

impl CountTree {
    /// `n` bits, all zero.
    pub fn new(n: usize) -> Self {
        let top = if n == 0 { 0 } else { 1usize << (usize::BITS - 1 - n.leading_zeros()) };
        Self { tree: vec![0; n + 1], bits: vec![false; n], ones: 0, top }
    }

    /// Number of bits.
    pub fn len(&self) -> usize {
        self.bits.len()
    }

    /// No bits at all.
    pub fn is_empty(&self) -> bool {
        self.bits.is_empty()
    }

    /// Bit `i`.
    pub fn get(&self, i: usize) -> bool {
        self.bits[i]
    }

    /// Number of ones.
    pub fn ones(&self) -> usize {
        self.ones as usize
    }

    /// Set bit `i` to `v`.
    pub fn set(&mut self, i: usize, v: bool) {
        if self.bits[i] == v {
            return;
        }
        self.bits[i] = v;
        let mut j = i + 1;
        while j < self.tree.len() {
            if v {
                self.tree[j] += 1;
            } else {
                self.tree[j] -= 1;
            }
            j += j & j.wrapping_neg();
        }
        if v {
            self.ones += 1;
        } else {
            self.ones -= 1;
        }
    }

    /// Index of the `k`-th one (0-based), if there are more than `k`.
    pub fn kth_one(&self, k: usize) -> Option<usize> {
        (k < self.ones()).then(|| self.descend(k as u32 + 1, |count, _| count))
    }

    /// Index of the `k`-th zero (0-based), if there are more than `k`.
    pub fn kth_zero(&self, k: usize) -> Option<usize> {
        (k < self.len() - self.ones()).then(|| self.descend(k as u32 + 1, |count, span| span as u32 - count))
    }

    /// The smallest index whose prefix holds `want` of what `count(ones, span)` counts
    /// per node (binary lifting: node `pos + step` spans `step` bits).
    fn descend(&self, mut want: u32, count: impl Fn(u32, usize) -> u32) -> usize {
        let (mut pos, mut step) = (0usize, self.top);
        while step > 0 {
            let next = pos + step;
            if next < self.tree.len() {
                let c = count(self.tree[next], step);
                if c < want {
                    pos = next;
                    want -= c;
                }
            }
            step >>= 1;
        }
        pos
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;
    use rand::Rng;

    #[test]
    fn order_statistics_match_a_scan() {
        let mut r = rng_for(7, 0);
        for n in [1usize, 2, 3, 5, 8, 13, 64, 100] {
            let mut t = CountTree::new(n);
            for _ in 0..4 * n {
                let i = r.random_range(0..n);
                t.set(i, r.random_bool(0.4));
                let ones: Vec<usize> = (0..n).filter(|&i| t.get(i)).collect();
                let zeros: Vec<usize> = (0..n).filter(|&i| !t.get(i)).collect();
                assert_eq!(t.ones(), ones.len());
                for (k, &i) in ones.iter().enumerate() {
                    assert_eq!(t.kth_one(k), Some(i), "n {n} k {k}");
                }
                for (k, &i) in zeros.iter().enumerate() {
                    assert_eq!(t.kth_zero(k), Some(i), "n {n} k {k}");
                }
                assert_eq!(t.kth_one(ones.len()), None);
                assert_eq!(t.kth_zero(zeros.len()), None);
            }
        }
    }

    #[test]
    fn the_tree_is_a_function_of_the_bits() {
        let (mut a, mut b) = (CountTree::new(10), CountTree::new(10));
        for i in [3, 7, 1, 3] {
            a.set(i, true);
        }
        a.set(7, false);
        for i in [1, 3] {
            b.set(i, true);
        }
        assert_eq!(a, b);
    }
}
