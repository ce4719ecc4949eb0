//! Scene samplers: determinism, placement rules and the feature-condition definition.

use mpn_sim::{
    condition_holds, sample_invalid_scene, sample_scene, BowlKind, Condition, Scene, SceneSpec,
    HOME_JOINTS, MAX_BOWLS, MIN_BOWL_GAP, PLACEMENT_X, PLACEMENT_Y, START_JOINT_NOISE,
};
use proptest::prelude::*;

fn check_layout(s: &Scene, spec: &SceneSpec) {
    assert!(
        spec.bowls.contains(&s.bowls.len()),
        "{} bowls",
        s.bowls.len()
    );
    assert!(s.target < s.bowls.len());
    for (i, a) in s.bowls.iter().enumerate() {
        assert!(
            a.x >= PLACEMENT_X.0
                && a.x <= PLACEMENT_X.1
                && a.y >= PLACEMENT_Y.0
                && a.y <= PLACEMENT_Y.1
        );
        for b in &s.bowls[i + 1..] {
            assert_ne!(a.kind, b.kind, "duplicate kind");
            let fd = a.footprint_distance(b).min(b.footprint_distance(a));
            assert!(fd >= MIN_BOWL_GAP, "bowls too close: {fd} {a:?} {b:?}");
            // Independent necessary condition: each footprint contains the disc of radius
            // edge/2, so the centres are at least the sum of those radii (+ gap) apart.
            let d = (a.x - b.x).hypot(a.y - b.y);
            assert!(
                d >= (a.edge() + b.edge()) / 2.0 + MIN_BOWL_GAP - 1e-4,
                "footprints overlap: {d}"
            );
        }
    }
    for (q, h) in s.start_joints.iter().zip(HOME_JOINTS) {
        assert!((q - h).abs() <= START_JOINT_NOISE + 1e-12);
    }
}

/// The definition in the issue, checked literally: `f` alone tells the target apart from
/// every other bowl, and each other feature of the target is shared with another bowl.
fn literal_condition(s: &Scene, f: Condition) -> bool {
    let t = s.target_bowl().kind;
    let others: Vec<BowlKind> = s
        .bowls
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != s.target)
        .map(|(_, b)| b.kind)
        .collect();
    let alone = others.iter().all(|k| !k.shares(t, f));
    let needed = f
        .others()
        .iter()
        .all(|g| others.iter().any(|k| k.shares(t, *g)));
    alone && needed
}

#[test]
fn same_seed_same_scene_and_different_seeds_differ() {
    for spec in [
        SceneSpec::default(),
        SceneSpec::conditioned(Condition::Shape),
        SceneSpec::six_bowls(None),
    ] {
        let a = sample_scene(42, &spec).unwrap();
        let b = sample_scene(42, &spec).unwrap();
        assert_eq!(a, b);
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&b).unwrap()
        );
        let c = sample_scene(43, &spec).unwrap();
        assert_ne!(a, c);
    }
}

#[test]
fn scene_roundtrips_through_serde() {
    let s = sample_scene(3, &SceneSpec::default()).unwrap();
    let back: Scene = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
    // serde_json's default float parser may be off by one ulp.
    assert_eq!(
        (back.target, back.seed, back.bowls.len()),
        (s.target, s.seed, s.bowls.len())
    );
    for (a, b) in back.bowls.iter().zip(&s.bowls) {
        assert_eq!(a.kind, b.kind);
        assert!(
            (a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12 && (a.yaw - b.yaw).abs() < 1e-12
        );
    }
    for (a, b) in back.start_joints.iter().zip(s.start_joints) {
        assert!((a - b).abs() < 1e-12);
    }
}

#[test]
fn bad_specs_are_errors() {
    #[allow(clippy::reversed_empty_ranges)]
    let ranges = [0..=3, 4..=3, 3..=7];
    for bowls in ranges {
        assert!(sample_scene(
            0,
            &SceneSpec {
                bowls,
                condition: None
            }
        )
        .is_err());
    }
    assert!(sample_scene(
        0,
        &SceneSpec {
            bowls: 1..=1,
            condition: Some(Condition::Color)
        }
    )
    .is_err());
    assert!(sample_scene(
        0,
        &SceneSpec {
            bowls: 1..=1,
            condition: None
        }
    )
    .is_ok());
}

#[test]
fn all_kinds_and_conditions_get_sampled() {
    let mut seen = [0usize; 20];
    for seed in 0..400 {
        let s = sample_scene(
            seed,
            &SceneSpec::conditioned(Condition::ALL[seed as usize % 3]),
        )
        .unwrap();
        seen[s.target_bowl().kind.index()] += 1;
    }
    assert!(seen.iter().all(|&n| n > 5), "{seen:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn conditioned_scenes_satisfy_their_definition(seed in any::<u64>(), c in 0usize..3, six in any::<bool>()) {
        let f = Condition::ALL[c];
        let spec = if six { SceneSpec::six_bowls(Some(f)) } else { SceneSpec::conditioned(f) };
        let s = sample_scene(seed, &spec).unwrap();
        check_layout(&s, &spec);
        prop_assert!(literal_condition(&s, f));
        prop_assert!(condition_holds(&s.kinds(), s.target, f));
        // The other two features do not tell the target apart.
        for g in f.others() {
            prop_assert!(!condition_holds(&s.kinds(), s.target, g));
        }
    }

    #[test]
    fn unconditioned_scenes_follow_the_layout_rules(seed in any::<u64>(), n in 1usize..=MAX_BOWLS) {
        let spec = SceneSpec { bowls: 1..=n, condition: None };
        let s = sample_scene(seed, &spec).unwrap();
        check_layout(&s, &spec);
    }

    #[test]
    fn invalid_scenes_name_an_absent_kind(seed in any::<u64>(), c in 0usize..4) {
        let spec = SceneSpec { bowls: 3..=6, condition: Condition::ALL.get(c).copied() };
        let (s, absent) = sample_invalid_scene(seed, &spec).unwrap();
        prop_assert_eq!(&s, &sample_scene(seed, &spec).unwrap());
        prop_assert!(s.bowls.iter().all(|b| b.kind != absent));
        let t = s.target_bowl().kind;
        let shared = Condition::ALL.iter().filter(|f| absent.shares(t, **f)).count();
        prop_assert_eq!(shared, 2, "not a near miss: {} vs {}", absent, t);
    }
}
