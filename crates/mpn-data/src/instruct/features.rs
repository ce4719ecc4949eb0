//! Sets of bowl features (size, shape, colour) and which of them single out a bowl.

use mpn_sim::{BowlKind, Condition};
use serde::{Deserialize, Serialize};

/// A set of bowl features (a subset of size, shape and colour). Serialized as the list of
/// feature names in the order size, shape, colour (`["size", "color"]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Features {
    /// Size is named.
    pub size: bool,
    /// Shape is named.
    pub shape: bool,
    /// Colour is named.
    pub color: bool,
}

impl Features {
    /// No feature.
    pub const NONE: Features = Features {
        size: false,
        shape: false,
        color: false,
    };
    /// All three features.
    pub const ALL: Features = Features {
        size: true,
        shape: true,
        color: true,
    };

    /// Exactly the feature `c`.
    pub fn only(c: Condition) -> Features {
        let mut f = Features::NONE;
        f.insert(c);
        f
    }

    /// Adds `c`.
    pub fn insert(&mut self, c: Condition) {
        match c {
            Condition::Size => self.size = true,
            Condition::Shape => self.shape = true,
            Condition::Color => self.color = true,
        }
    }

    /// Whether `c` is in the set.
    pub fn contains(self, c: Condition) -> bool {
        match c {
            Condition::Size => self.size,
            Condition::Shape => self.shape,
            Condition::Color => self.color,
        }
    }

    /// Number of features in the set.
    pub fn len(self) -> usize {
        self.size as usize + self.shape as usize + self.color as usize
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.len() == 0
    }

    /// The features in the set, in the order size, shape, colour.
    pub fn iter(self) -> impl Iterator<Item = Condition> {
        [Condition::Size, Condition::Shape, Condition::Color]
            .into_iter()
            .filter(move |c| self.contains(*c))
    }

    /// All eight subsets, by increasing size (then size before shape before colour).
    pub fn subsets() -> [Features; 8] {
        let f = |size, shape, color| Features { size, shape, color };
        [
            f(false, false, false),
            f(true, false, false),
            f(false, true, false),
            f(false, false, true),
            f(true, true, false),
            f(true, false, true),
            f(false, true, true),
            f(true, true, true),
        ]
    }

    /// Whether `a` and `b` agree on every feature in the set.
    pub fn agree(self, a: BowlKind, b: BowlKind) -> bool {
        self.iter().all(|c| a.shares(b, c))
    }

    /// Whether naming these features of `kinds[target]` picks out that bowl alone: no other
    /// bowl of `kinds` agrees with it on all of them. `false` for an out-of-range target.
    pub fn identifies(self, kinds: &[BowlKind], target: usize) -> bool {
        let Some(&t) = kinds.get(target) else {
            return false;
        };
        kinds
            .iter()
            .enumerate()
            .all(|(i, k)| i == target || !self.agree(*k, t))
    }
}

impl Serialize for Features {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

impl<'de> Deserialize<'de> for Features {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let list = Vec::<Condition>::deserialize(d)?;
        let mut f = Features::NONE;
        for c in list {
            if f.contains(c) {
                return Err(serde::de::Error::custom(format!(
                    "feature `{}` listed twice",
                    c.name()
                )));
            }
            f.insert(c);
        }
        Ok(f)
    }
}

/// Every feature set of minimal size that tells `kinds[target]` apart from all other bowls
/// (see [`Features::identifies`]), in [`Features::subsets`] order. Empty when no set does
/// (two bowls of the same kind) or `target` is out of range. A scene with a single bowl
/// gives `[Features::NONE]`.
pub fn minimal_feature_sets(kinds: &[BowlKind], target: usize) -> Vec<Features> {
    distinguishing_sets(kinds, target, |f| f.identifies(kinds, target))
}

fn distinguishing_sets(
    kinds: &[BowlKind],
    target: usize,
    ok: impl Fn(Features) -> bool,
) -> Vec<Features> {
    if target >= kinds.len() {
        return Vec::new();
    }
    for k in 0..=3 {
        let sets: Vec<Features> = Features::subsets()
            .into_iter()
            .filter(|f| f.len() == k && ok(*f))
            .collect();
        if !sets.is_empty() {
            return sets;
        }
    }
    Vec::new()
}
