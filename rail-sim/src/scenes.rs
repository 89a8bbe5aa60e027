//! Reproducible scene splits. A scene is fully determined by its seed (map, objects,
//! traffic), so a split is a range of seeds.

/// A named range of scene seeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scenes {
    /// Split name.
    pub name: &'static str,
    /// First seed.
    pub start: u64,
    /// Number of scenes.
    pub count: u64,
}

impl Scenes {
    /// Training scenes: 50 from seed 100 (HACO's setting).
    pub const fn train() -> Self {
        Self { name: "train", start: 100, count: 50 }
    }
    /// Validation scenes: 50 from seed 500 (disjoint from train and test).
    pub const fn validation() -> Self {
        Self { name: "validation", start: 500, count: 50 }
    }
    /// Held-out test scenes: 100 from seed 1000.
    pub const fn test() -> Self {
        Self { name: "test", start: 1000, count: 100 }
    }
    /// The seeds of the split.
    pub fn seeds(&self) -> core::ops::Range<u64> {
        self.start..self.start + self.count
    }
    /// Seed of scene `i` of the split (wrapping around).
    pub fn seed(&self, i: u64) -> u64 {
        self.start + i % self.count
    }
    /// The split holds `seed`.
    pub fn contains(&self, seed: u64) -> bool {
        self.seeds().contains(&seed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_are_disjoint_and_stable() {
        let (a, b, c) = (Scenes::train(), Scenes::validation(), Scenes::test());
        assert_eq!(a.seeds().next(), Some(100));
        assert_eq!(c.seeds().next(), Some(1000));
        assert_eq!(a.seeds().count(), 50);
        for s in a.seeds() {
            assert!(!b.contains(s) && !c.contains(s));
        }
        for s in b.seeds() {
            assert!(!c.contains(s));
        }
        assert_eq!(a.seed(51), 101);
    }
}
