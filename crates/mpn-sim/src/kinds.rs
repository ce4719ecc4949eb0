//! Bowl features: size × shape × colour = 20 kinds, and the feature conditions.

use serde::{Deserialize, Serialize};

/// Bowl size. The bounding-box edge is [`Size::edge`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Size {
    /// 12.5 cm bounding-box edge.
    Small,
    /// 17.5 cm bounding-box edge.
    Large,
}

impl Size {
    /// Every size, in index order.
    pub const ALL: [Size; 2] = [Size::Small, Size::Large];

    /// Lower-case name (`"small"`, `"large"`), as in the serde form.
    pub fn name(self) -> &'static str {
        match self {
            Size::Small => "small",
            Size::Large => "large",
        }
    }

    /// Outer bounding-box edge of the bowl footprint, metres (diameter for round bowls).
    pub fn edge(self) -> f64 {
        match self {
            Size::Small => crate::SMALL_BOWL_EDGE,
            Size::Large => crate::LARGE_BOWL_EDGE,
        }
    }

    /// Height of the bowl's walls above the table, metres.
    pub fn wall_height(self) -> f64 {
        match self {
            Size::Small => crate::SMALL_BOWL_HEIGHT,
            Size::Large => crate::LARGE_BOWL_HEIGHT,
        }
    }

    /// Position in [`Size::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Bowl footprint shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// A ring of wall segments (a regular polygon with [`crate::ROUND_BOWL_SEGMENTS`] sides).
    Round,
    /// Four straight walls; placed at a random yaw.
    Square,
}

impl Shape {
    /// Every shape, in index order.
    pub const ALL: [Shape; 2] = [Shape::Round, Shape::Square];

    /// Lower-case name (`"round"`, `"square"`).
    pub fn name(self) -> &'static str {
        match self {
            Shape::Round => "round",
            Shape::Square => "square",
        }
    }

    /// Position in [`Shape::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Bowl colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Color {
    /// RGB (215, 40, 40).
    Red,
    /// RGB (40, 170, 60).
    Green,
    /// RGB (40, 80, 215).
    Blue,
    /// RGB (235, 205, 30).
    Yellow,
    /// RGB (245, 120, 200).
    Pink,
}

impl Color {
    /// Every colour, in index order.
    pub const ALL: [Color; 5] = [
        Color::Red,
        Color::Green,
        Color::Blue,
        Color::Yellow,
        Color::Pink,
    ];

    /// Lower-case name (`"red"`, …).
    pub fn name(self) -> &'static str {
        match self {
            Color::Red => "red",
            Color::Green => "green",
            Color::Blue => "blue",
            Color::Yellow => "yellow",
            Color::Pink => "pink",
        }
    }

    /// Albedo used by the renderer, sRGB bytes.
    pub fn rgb(self) -> [u8; 3] {
        match self {
            Color::Red => [215, 40, 40],
            Color::Green => [40, 170, 60],
            Color::Blue => [40, 80, 215],
            Color::Yellow => [235, 205, 30],
            Color::Pink => [245, 120, 200],
        }
    }

    /// Position in [`Color::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One of the 20 bowl kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct BowlKind {
    /// Small or large.
    pub size: Size,
    /// Round or square.
    pub shape: Shape,
    /// One of five colours.
    pub color: Color,
}

impl BowlKind {
    /// Number of kinds.
    pub const COUNT: usize = 20;

    /// Every kind, ordered by [`BowlKind::index`] (`size * 10 + shape * 5 + color`).
    pub const ALL: [BowlKind; 20] = {
        let mut all = [BowlKind {
            size: Size::Small,
            shape: Shape::Round,
            color: Color::Red,
        }; 20];
        let mut i = 0;
        while i < 20 {
            all[i] = BowlKind {
                size: Size::ALL[i / 10],
                shape: Shape::ALL[(i / 5) % 2],
                color: Color::ALL[i % 5],
            };
            i += 1;
        }
        all
    };

    /// Builds a kind.
    pub fn new(size: Size, shape: Shape, color: Color) -> Self {
        BowlKind { size, shape, color }
    }

    /// Index in `0..20`: `size * 10 + shape * 5 + color`.
    pub fn index(self) -> usize {
        self.size.index() * 10 + self.shape.index() * 5 + self.color.index()
    }

    /// Inverse of [`BowlKind::index`]; `None` for `i >= 20`.
    pub fn from_index(i: usize) -> Option<Self> {
        BowlKind::ALL.get(i).copied()
    }

    /// `"small red round"`-style description: size, colour, shape.
    pub fn describe(self) -> String {
        format!(
            "{} {} {}",
            self.size.name(),
            self.color.name(),
            self.shape.name()
        )
    }

    /// Whether `self` and `other` have the same value of `feature`.
    pub fn shares(self, other: BowlKind, feature: Condition) -> bool {
        match feature {
            Condition::Color => self.color == other.color,
            Condition::Size => self.size == other.size,
            Condition::Shape => self.shape == other.shape,
        }
    }
}

impl std::fmt::Display for BowlKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe())
    }
}

/// The feature that tells the target bowl apart from the others in a conditioned scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Condition {
    /// Only the target has its colour.
    Color,
    /// Only the target has its size.
    Size,
    /// Only the target has its shape.
    Shape,
}

impl Condition {
    /// Every condition.
    pub const ALL: [Condition; 3] = [Condition::Color, Condition::Size, Condition::Shape];

    /// Lower-case name (`"color"`, `"size"`, `"shape"`).
    pub fn name(self) -> &'static str {
        match self {
            Condition::Color => "color",
            Condition::Size => "size",
            Condition::Shape => "shape",
        }
    }

    /// The two features that are not `self`.
    pub fn others(self) -> [Condition; 2] {
        match self {
            Condition::Color => [Condition::Size, Condition::Shape],
            Condition::Size => [Condition::Color, Condition::Shape],
            Condition::Shape => [Condition::Color, Condition::Size],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kind_index_roundtrip_and_all_distinct() {
        for (i, k) in BowlKind::ALL.iter().enumerate() {
            assert_eq!(k.index(), i);
            assert_eq!(BowlKind::from_index(i), Some(*k));
        }
        assert_eq!(BowlKind::from_index(20), None);
        let set: std::collections::HashSet<_> = BowlKind::ALL.iter().collect();
        assert_eq!(set.len(), 20);
    }

    #[test]
    fn serde_is_lowercase() {
        let k = BowlKind::new(Size::Large, Shape::Square, Color::Pink);
        let s = serde_json::to_string(&k).unwrap();
        assert_eq!(s, r#"{"size":"large","shape":"square","color":"pink"}"#);
        let back: BowlKind = serde_json::from_str(&s).unwrap();
        assert_eq!(back, k);
        assert_eq!(
            serde_json::to_string(&Condition::Color).unwrap(),
            "\"color\""
        );
    }

    #[test]
    fn colours_are_distinct() {
        for a in Color::ALL {
            for b in Color::ALL {
                if a != b {
                    let (ra, rb) = (a.rgb(), b.rgb());
                    let d: i32 = (0..3).map(|i| (ra[i] as i32 - rb[i] as i32).abs()).sum();
                    assert!(d > 100, "{a:?} vs {b:?}");
                }
            }
        }
    }
}
