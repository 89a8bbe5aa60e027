//! A sum-tree: leaf priorities with O(log n) update and O(log n) sampling proportional to
//! priority.
//!
//! Stored as an implicit binary tree over a power-of-two number of leaves, sums in f64.
//! An update rewrites the leaf and *recomputes* every ancestor from its two children
//! (instead of adding a delta), so the internal sums never drift from the leaves however
//! many updates are made.

/// Priorities of `capacity` slots with prefix-sum search.
#[derive(Clone, Debug, PartialEq)]
pub struct SumTree {
    capacity: usize,
    leaves: usize,
    nodes: Vec<f64>,
}

impl SumTree {
    /// A tree of `capacity` slots, all of priority 0.
    ///
    /// # Panics
    /// If `capacity` is zero (replay configs are validated before trees are built).
    pub fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "sum-tree capacity must be positive");
        let leaves = capacity.next_power_of_two();
        Self { capacity, leaves, nodes: vec![0.0; 2 * leaves] }
    }

    /// Number of slots.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Sum of all priorities.
    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// Priority of slot `i`.
    pub fn get(&self, i: usize) -> f64 {
        self.nodes[self.leaves + i]
    }

    /// Set slot `i` to priority `p`; a negative or non-finite `p` is stored as 0 so one bad
    /// TD error cannot poison every sum above it.
    ///
    /// # Panics
    /// If `i >= capacity`.
    pub fn set(&mut self, i: usize, p: f64) {
        assert!(i < self.capacity, "slot {i} outside sum-tree of {}", self.capacity);
        let p = if p.is_finite() && p > 0.0 { p } else { 0.0 };
        let mut k = self.leaves + i;
        self.nodes[k] = p;
        while k > 1 {
            k /= 2;
            self.nodes[k] = self.nodes[2 * k] + self.nodes[2 * k + 1];
        }
    }

    /// The slot whose cumulative-priority interval contains `mass`, for `mass` in
    /// `[0, total)`: slot `i` is returned for `mass` in `[sum_{j<i} p_j, sum_{j<=i} p_j)`.
    /// Out-of-range masses are clamped, and a zero-priority slot is never returned while
    /// any slot has positive priority. Returns `None` when every priority is 0.
    pub fn find(&self, mass: f64) -> Option<usize> {
        if self.total() <= 0.0 {
            return None;
        }
        let mut m = if mass.is_finite() { mass.max(0.0) } else { 0.0 };
        let mut k = 1;
        while k < self.leaves {
            let (l, r) = (2 * k, 2 * k + 1);
            // Rounding can leave `m` at or past the left sum when the right subtree is
            // empty; never walk into an empty subtree.
            if (m < self.nodes[l] || self.nodes[r] <= 0.0) && self.nodes[l] > 0.0 {
                k = l;
            } else {
                m -= self.nodes[l];
                k = r;
            }
        }
        Some(k - self.leaves)
    }

    /// The leaf priorities in slot order.
    pub fn leaves(&self) -> &[f64] {
        &self.nodes[self.leaves..self.leaves + self.capacity]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;
    use proptest::prelude::*;
    use rand::Rng;

    #[test]
    fn find_walks_the_prefix_sums() {
        let mut t = SumTree::new(5);
        for (i, p) in [1.0, 0.0, 2.0, 3.0, 0.5].into_iter().enumerate() {
            t.set(i, p);
        }
        assert_eq!(t.total(), 6.5);
        assert_eq!(t.find(0.0), Some(0));
        assert_eq!(t.find(0.999), Some(0));
        assert_eq!(t.find(1.0), Some(2));
        assert_eq!(t.find(2.999), Some(2));
        assert_eq!(t.find(3.0), Some(3));
        assert_eq!(t.find(6.0), Some(4));
        assert_eq!(t.find(100.0), Some(4));
        assert_eq!(t.find(-1.0), Some(0));
        assert_eq!(t.find(f64::NAN), Some(0));
        t.set(4, f64::NAN);
        assert_eq!(t.get(4), 0.0);
        assert_eq!(t.find(6.4), Some(3));
        assert_eq!(SumTree::new(3).find(0.0), None);
    }

    #[test]
    fn sampling_frequencies_follow_priorities() {
        let ps = [0.5, 4.0, 0.0, 1.5, 2.0, 0.25, 1.75];
        let mut t = SumTree::new(ps.len());
        for (i, &p) in ps.iter().enumerate() {
            t.set(i, p);
        }
        let mut rng = rng_for(42, 0);
        let n = 200_000;
        let mut counts = [0usize; 7];
        for _ in 0..n {
            let m = rng.random::<f64>() * t.total();
            counts[t.find(m).unwrap()] += 1;
        }
        let total: f64 = ps.iter().sum();
        for (i, (&c, &p)) in counts.iter().zip(&ps).enumerate() {
            let expect = p / total;
            let got = c as f64 / n as f64;
            // 5 standard deviations of a binomial proportion.
            let sd = (expect * (1.0 - expect) / n as f64).sqrt();
            assert!((got - expect).abs() <= 5.0 * sd + 1e-12, "slot {i}: {got} vs {expect}");
        }
        assert_eq!(counts[2], 0);
    }

    proptest! {
        #[test]
        fn total_equals_sum_of_leaves(cap in 1usize..200, ops in proptest::collection::vec((0usize..200, 0.0f64..10.0), 1..300)) {
            let mut t = SumTree::new(cap);
            let mut shadow = vec![0.0f64; cap];
            for (i, p) in ops {
                let i = i % cap;
                t.set(i, p);
                shadow[i] = p;
                let s: f64 = shadow.iter().sum();
                prop_assert!((t.total() - s).abs() <= 1e-9 * (1.0 + s));
            }
            prop_assert_eq!(t.leaves(), &shadow[..]);
        }

        #[test]
        fn find_returns_a_positive_slot_containing_the_mass(ps in proptest::collection::vec(0.0f64..5.0, 1..64), u in 0.0f64..1.0) {
            let mut t = SumTree::new(ps.len());
            for (i, &p) in ps.iter().enumerate() { t.set(i, p); }
            if let Some(i) = t.find(u * t.total()) {
                prop_assert!(ps[i] > 0.0);
                let before: f64 = ps[..i].iter().sum();
                let m = u * t.total();
                prop_assert!(m >= before - 1e-9 && m < before + ps[i] + 1e-9);
            } else {
                prop_assert!(ps.iter().all(|&p| p == 0.0));
            }
        }
    }
}
