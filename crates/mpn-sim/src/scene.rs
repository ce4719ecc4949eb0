//! Scenes: bowls on the table, a target, and the arm's start state; seeded samplers.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::kinds::{BowlKind, Color, Condition, Shape, Size};
use crate::{SimError, HOME_JOINTS, START_JOINT_NOISE};

/// Bowl centres are sampled uniformly in `x ∈ PLACEMENT_X` (metres, base frame)…
pub const PLACEMENT_X: (f64, f64) = (0.22, 0.68);
/// … and `y ∈ PLACEMENT_Y`.
pub const PLACEMENT_Y: (f64, f64) = (-0.32, 0.32);
/// Minimum distance between the footprints (outer walls) of two bowls, metres.
pub const MIN_BOWL_GAP: f64 = 0.02;
/// Most bowls a scene may hold.
pub const MAX_BOWLS: usize = 6;
/// Wall thickness of every bowl, metres.
pub const BOWL_WALL: f64 = 0.01;
/// Floor thickness of every bowl (the floor sits on the table), metres.
pub const BOWL_FLOOR: f64 = 0.006;

/// One bowl on the table.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bowl {
    /// Size, shape and colour.
    pub kind: BowlKind,
    /// Centre x on the table, metres, robot base frame.
    pub x: f64,
    /// Centre y on the table, metres, robot base frame.
    pub y: f64,
    /// Rotation about +z, radians (0 for round bowls; uniform in `[0, π/2)` for square ones).
    pub yaw: f64,
}

impl Bowl {
    /// Outer bounding-box edge (diameter for round bowls), metres.
    pub fn edge(&self) -> f64 {
        self.kind.size.edge()
    }

    /// Wall height above the table, metres.
    pub fn height(&self) -> f64 {
        self.kind.size.wall_height()
    }

    /// Pose of the bowl frame (centre on the table top, z up, rotated by `yaw`).
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x, self.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw),
        )
    }

    /// Centre on the table top.
    pub fn centre(&self) -> Point3<f64> {
        Point3::new(self.x, self.y, 0.0)
    }

    /// Whether the point `p` (base frame) lies in the bowl's interior: inside the inner
    /// walls in plan view and below the rim.
    pub fn interior_contains(&self, p: [f64; 3]) -> bool {
        let local = self.pose().inverse_transform_point(&Point3::from(p));
        if local.z > self.height() || local.z < -0.01 {
            return false;
        }
        let inner = self.edge() / 2.0 - BOWL_WALL;
        match self.kind.shape {
            Shape::Round => local.x.hypot(local.y) < inner,
            Shape::Square => local.x.abs() < inner && local.y.abs() < inner,
        }
    }

    /// Distance between the plan-view footprints of two bowls (0 when they overlap), metres.
    /// Exact, in f64: round footprints are discs of diameter `edge`, square ones squares of
    /// side `edge` rotated by `yaw`.
    pub fn footprint_distance(&self, other: &Bowl) -> f64 {
        match (self.kind.shape, other.kind.shape) {
            (Shape::Round, Shape::Round) => ((self.x - other.x).hypot(self.y - other.y)
                - (self.edge() + other.edge()) / 2.0)
                .max(0.0),
            (Shape::Square, Shape::Round) => {
                (polygon_point_distance(&self.corners(), [other.x, other.y]) - other.edge() / 2.0)
                    .max(0.0)
            }
            (Shape::Round, Shape::Square) => other.footprint_distance(self),
            (Shape::Square, Shape::Square) => polygon_distance(&self.corners(), &other.corners()),
        }
    }

    /// Corners of the square footprint (counter-clockwise).
    fn corners(&self) -> [[f64; 2]; 4] {
        let r = self.edge() / 2.0;
        let (s, c) = self.yaw.sin_cos();
        [[r, r], [-r, r], [-r, -r], [r, -r]]
            .map(|[u, v]| [self.x + c * u - s * v, self.y + s * u + c * v])
    }
}

fn segment_point_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Whether `p` is inside the convex counter-clockwise polygon.
fn polygon_contains(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    (0..poly.len()).all(|i| {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
    })
}

/// Distance from a point to a convex polygon (0 inside).
fn polygon_point_distance(poly: &[[f64; 2]], p: [f64; 2]) -> f64 {
    if polygon_contains(poly, p) {
        return 0.0;
    }
    (0..poly.len())
        .map(|i| segment_point_distance(poly[i], poly[(i + 1) % poly.len()], p))
        .fold(f64::INFINITY, f64::min)
}

/// Distance between two convex counter-clockwise polygons (0 when they overlap): if no
/// edge of either separates them they overlap; otherwise the closest pair involves a
/// vertex of one and an edge of the other.
fn polygon_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let separated = |p: &[[f64; 2]], q: &[[f64; 2]]| {
        (0..p.len()).any(|i| {
            let (s, e) = (p[i], p[(i + 1) % p.len()]);
            let n = [e[1] - s[1], s[0] - e[0]]; // outward normal
            q.iter()
                .all(|v| (v[0] - s[0]) * n[0] + (v[1] - s[1]) * n[1] > 0.0)
        })
    };
    if !separated(a, b) && !separated(b, a) {
        return 0.0;
    }
    let ab = a.iter().map(|p| polygon_point_distance(b, *p));
    let ba = b.iter().map(|p| polygon_point_distance(a, *p));
    ab.chain(ba).fold(f64::INFINITY, f64::min)
}

/// A sampled scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The bowls, in no particular order.
    pub bowls: Vec<Bowl>,
    /// Index into `bowls` of the target. (For [`sample_invalid_scene`]: the near-miss bowl.)
    pub target: usize,
    /// Arm start configuration, radians.
    pub start_joints: [f64; 6],
    /// The seed the scene was sampled from.
    pub seed: u64,
}

impl Scene {
    /// The target bowl.
    pub fn target_bowl(&self) -> &Bowl {
        &self.bowls[self.target]
    }

    /// Kinds of all bowls, in order.
    pub fn kinds(&self) -> Vec<BowlKind> {
        self.bowls.iter().map(|b| b.kind).collect()
    }

    /// Index of the bowl whose interior contains `p`, if any.
    pub fn bowl_containing(&self, p: [f64; 3]) -> Option<usize> {
        self.bowls.iter().position(|b| b.interior_contains(p))
    }
}

/// What to sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneSpec {
    /// Number of bowls, drawn uniformly from this range (within `1..=MAX_BOWLS`).
    pub bowls: std::ops::RangeInclusive<usize>,
    /// Feature that must tell the target apart, or `None` for an unconditioned scene.
    pub condition: Option<Condition>,
}

impl Default for SceneSpec {
    /// 3–5 bowls, unconditioned.
    fn default() -> Self {
        SceneSpec {
            bowls: 3..=5,
            condition: None,
        }
    }
}

impl SceneSpec {
    /// 3–5 bowls where `condition` tells the target apart.
    pub fn conditioned(condition: Condition) -> Self {
        SceneSpec {
            bowls: 3..=5,
            condition: Some(condition),
        }
    }

    /// The special evaluation condition: exactly six bowls.
    pub fn six_bowls(condition: Option<Condition>) -> Self {
        SceneSpec {
            bowls: 6..=6,
            condition,
        }
    }

    fn validate(&self) -> Result<(), SimError> {
        let (lo, hi) = (*self.bowls.start(), *self.bowls.end());
        let min = if self.condition.is_some() { 2 } else { 1 };
        if lo > hi || lo < min || hi > MAX_BOWLS {
            return Err(SimError::InvalidArgument {
                what: "spec.bowls",
                message: format!(
                    "bowl count range {lo}..={hi} must be non-empty and within {min}..={MAX_BOWLS}"
                ),
            });
        }
        Ok(())
    }
}

/// Whether `kinds[target]` is told apart by `condition` alone, as the conditioned sampler
/// guarantees: (1) every other bowl differs from the target in `condition`, and (2) some
/// other bowl equals the target in both remaining features, so neither of them (nor their
/// combination) identifies the target. All kinds must also be distinct.
pub fn condition_holds(kinds: &[BowlKind], target: usize, condition: Condition) -> bool {
    let Some(&t) = kinds.get(target) else {
        return false;
    };
    let distinct = kinds
        .iter()
        .enumerate()
        .all(|(i, a)| kinds[i + 1..].iter().all(|b| a != b));
    let others = || kinds.iter().enumerate().filter(move |(i, _)| *i != target);
    let unique = others().all(|(_, k)| !k.shares(t, condition));
    let [g1, g2] = condition.others();
    let twin = others().any(|(_, k)| k.shares(t, g1) && k.shares(t, g2));
    distinct && unique && twin
}

fn sample_kinds(
    rng: &mut ChaCha8Rng,
    n: usize,
    condition: Option<Condition>,
) -> (Vec<BowlKind>, usize) {
    let mut kinds = Vec::with_capacity(n);
    match condition {
        None => {
            let mut all = BowlKind::ALL.to_vec();
            all.shuffle(rng);
            kinds.extend_from_slice(&all[..n]);
        }
        Some(f) => {
            let t = BowlKind::ALL[rng.random_range(0..BowlKind::COUNT)];
            let mut twin = t;
            match f {
                Condition::Color => {
                    let others: Vec<Color> =
                        Color::ALL.into_iter().filter(|c| *c != t.color).collect();
                    twin.color = others[rng.random_range(0..others.len())];
                }
                Condition::Size => {
                    twin.size = if t.size == Size::Small {
                        Size::Large
                    } else {
                        Size::Small
                    }
                }
                Condition::Shape => {
                    twin.shape = if t.shape == Shape::Round {
                        Shape::Square
                    } else {
                        Shape::Round
                    }
                }
            }
            let mut pool: Vec<BowlKind> = BowlKind::ALL
                .into_iter()
                .filter(|k| !k.shares(t, f) && *k != twin)
                .collect();
            pool.shuffle(rng);
            kinds.push(t);
            kinds.push(twin);
            kinds.extend_from_slice(&pool[..n - 2]);
        }
    }
    // Shuffle the order; the target is whatever lands where kind 0 went.
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let shuffled: Vec<BowlKind> = order.iter().map(|&i| kinds[i]).collect();
    let target = match condition {
        None => rng.random_range(0..n),
        Some(_) => order.iter().position(|&i| i == 0).unwrap_or(0),
    };
    (shuffled, target)
}

fn place(rng: &mut ChaCha8Rng, kinds: &[BowlKind]) -> Option<Vec<Bowl>> {
    let mut bowls: Vec<Bowl> = Vec::with_capacity(kinds.len());
    // Place large bowls first: they are the hardest to fit.
    let mut order: Vec<usize> = (0..kinds.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(kinds[i].size));
    let mut placed: Vec<Option<Bowl>> = vec![None; kinds.len()];
    for &i in &order {
        let kind = kinds[i];
        let mut ok = None;
        for _ in 0..200 {
            let b = Bowl {
                kind,
                x: rng.random_range(PLACEMENT_X.0..=PLACEMENT_X.1),
                y: rng.random_range(PLACEMENT_Y.0..=PLACEMENT_Y.1),
                yaw: match kind.shape {
                    Shape::Round => 0.0,
                    Shape::Square => rng.random_range(0.0..std::f64::consts::FRAC_PI_2),
                },
            };
            if bowls
                .iter()
                .all(|o| b.footprint_distance(o) >= MIN_BOWL_GAP)
            {
                ok = Some(b);
                break;
            }
        }
        let b = ok?;
        bowls.push(b);
        placed[i] = Some(b);
    }
    placed.into_iter().collect()
}

fn sample_start(rng: &mut ChaCha8Rng) -> [f64; 6] {
    std::array::from_fn(|i| {
        HOME_JOINTS[i] + rng.random_range(-START_JOINT_NOISE..=START_JOINT_NOISE)
    })
}

const PLACEMENT_ATTEMPTS: usize = 500;

/// Samples a scene, deterministically in `seed`.
///
/// Rules: the bowl count is uniform in `spec.bowls`; all kinds are distinct; with
/// `spec.condition = Some(F)` the kinds satisfy [`condition_holds`] (the target is the only
/// bowl with its F value, a "twin" bowl matches it in the other two features, the rest are
/// random kinds that differ from the target in F); with `None` the kinds are a uniform
/// random set and the target is uniform among them. Centres are uniform in
/// [`PLACEMENT_X`] × [`PLACEMENT_Y`] with footprints at least [`MIN_BOWL_GAP`] apart
/// (rejection sampling, large bowls first); square bowls get a uniform yaw in `[0, π/2)`.
/// The start configuration is [`HOME_JOINTS`] plus uniform noise of ±[`START_JOINT_NOISE`]
/// per joint.
pub fn sample_scene(seed: u64, spec: &SceneSpec) -> Result<Scene, SimError> {
    spec.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = rng.random_range(spec.bowls.clone());
    let (kinds, target) = sample_kinds(&mut rng, n, spec.condition);
    for _ in 0..PLACEMENT_ATTEMPTS {
        if let Some(bowls) = place(&mut rng, &kinds) {
            let start_joints = sample_start(&mut rng);
            return Ok(Scene {
                bowls,
                target,
                start_joints,
                seed,
            });
        }
    }
    Err(SimError::SceneSampling {
        seed,
        attempts: PLACEMENT_ATTEMPTS,
        reason: format!("could not place {n} bowls {MIN_BOWL_GAP} m apart in the placement region"),
    })
}

/// Samples a scene (as [`sample_scene`]) plus a bowl kind that is absent from it, for
/// uncertainty tests. The absent kind is a *near miss* of the target when possible — it
/// differs from `scene.target`'s kind in exactly one feature (never the twin or any other
/// bowl present) — otherwise any absent kind; chosen uniformly with the scene's rng.
/// `scene.target` is the near-miss bowl.
pub fn sample_invalid_scene(seed: u64, spec: &SceneSpec) -> Result<(Scene, BowlKind), SimError> {
    let scene = sample_scene(seed, spec)?;
    // A separate stream so the scene itself is identical to `sample_scene(seed, spec)`.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x00ab_5e17_u64.rotate_left(40));
    let present = scene.kinds();
    let t = scene.target_bowl().kind;
    let absent: Vec<BowlKind> = BowlKind::ALL
        .into_iter()
        .filter(|k| !present.contains(k))
        .collect();
    let near: Vec<BowlKind> = absent
        .iter()
        .copied()
        .filter(|k| Condition::ALL.iter().filter(|f| k.shares(t, **f)).count() == 2)
        .collect();
    let pool = if near.is_empty() { &absent } else { &near };
    let kind = pool[rng.random_range(0..pool.len())];
    Ok((scene, kind))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interior_test_matches_geometry() {
        let b = Bowl {
            kind: BowlKind::new(Size::Small, Shape::Square, Color::Red),
            x: 0.5,
            y: 0.1,
            yaw: std::f64::consts::FRAC_PI_4,
        };
        assert!(b.interior_contains([0.5, 0.1, 0.02]));
        // Corner direction of the rotated square: x axis of bowl is at 45°.
        let inner = 0.0625 - BOWL_WALL - 0.002;
        let c = b.pose() * Point3::new(inner, inner, 0.02);
        assert!(b.interior_contains([c.x, c.y, c.z]));
        assert!(!b.interior_contains([0.5 + 0.08, 0.1, 0.02]));
        assert!(!b.interior_contains([0.5, 0.1, 0.2]));
    }

    #[test]
    fn footprint_distance_round_round() {
        let k = BowlKind::new(Size::Large, Shape::Round, Color::Red);
        let a = Bowl {
            kind: k,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let b = Bowl {
            kind: k,
            x: 0.3,
            y: 0.0,
            yaw: 0.0,
        };
        assert!((a.footprint_distance(&b) - (0.3 - 0.175)).abs() < 1e-4);
        let c = Bowl {
            kind: k,
            x: 0.1,
            y: 0.0,
            yaw: 0.0,
        };
        assert!(a.footprint_distance(&c) < 1e-6);
    }

    #[test]
    fn footprint_distance_squares_and_mixed() {
        let sq = BowlKind::new(Size::Large, Shape::Square, Color::Red);
        let rd = BowlKind::new(Size::Small, Shape::Round, Color::Red);
        let a = Bowl {
            kind: sq,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let b = Bowl {
            kind: sq,
            x: 0.3,
            y: 0.0,
            yaw: 0.0,
        };
        assert!((a.footprint_distance(&b) - 0.125).abs() < 1e-12);
        // Rotated by 45°: the corner points at the other square, half-diagonal 0.1237.
        let c = Bowl {
            kind: sq,
            x: 0.3,
            y: 0.0,
            yaw: std::f64::consts::FRAC_PI_4,
        };
        let want = 0.3 - 0.0875 - 0.0875 * std::f64::consts::SQRT_2;
        assert!((a.footprint_distance(&c) - want).abs() < 1e-12);
        assert!((c.footprint_distance(&a) - want).abs() < 1e-12);
        // Corner to disc.
        let d = Bowl {
            kind: rd,
            x: 0.2,
            y: 0.2,
            yaw: 0.0,
        };
        let want = (0.2f64 - 0.0875).hypot(0.2 - 0.0875) - 0.0625;
        assert!((a.footprint_distance(&d) - want).abs() < 1e-12);
        assert!((d.footprint_distance(&a) - want).abs() < 1e-12);
        // Overlapping crossing squares without vertices inside each other.
        let e = Bowl {
            kind: sq,
            x: 0.0,
            y: 0.0,
            yaw: std::f64::consts::FRAC_PI_4,
        };
        assert_eq!(a.footprint_distance(&e), 0.0);
    }
}
