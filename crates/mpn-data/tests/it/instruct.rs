//! The instruction generator: vocabulary, minimal naming, conditions, held-out split and
//! the number of distinct sentences.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::hash::{DefaultHasher, Hash, Hasher};

use mpn_data::instruct::{
    bowl_words, color_words, describe, describe_absent, describe_kind, describe_kind_styled,
    for_each_sentence, held_out_words, minimal_feature_sets, shape_words, size_words, vocabulary,
    Features, Split, Style, CARRY_VERBS, DROP_VERBS, MOVE_VERBS, NOUNS, OBJECTS, PUT_VERBS,
    TEMPLATES,
};
use mpn_sim::{sample_scene, BowlKind, Color, Condition, SceneSpec, Shape, Size};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn glove_vocab() -> HashSet<String> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/glove/vocab.txt");
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

/// Adjective word → (feature, value index); panics if a word names two things.
fn adjectives() -> HashMap<&'static str, (Condition, usize)> {
    let mut m = HashMap::new();
    let mut add = |c: Condition, v: usize, words: Vec<&'static str>| {
        for w in words {
            assert!(m.insert(w, (c, v)).is_none(), "`{w}` is ambiguous");
        }
    };
    for c in Color::ALL {
        add(
            Condition::Color,
            c.index(),
            color_words(c).words().collect(),
        );
    }
    for s in Size::ALL {
        add(Condition::Size, s.index(), size_words(s).words().collect());
    }
    for s in Shape::ALL {
        add(
            Condition::Shape,
            s.index(),
            shape_words(s).words().collect(),
        );
    }
    m
}

fn value(kind: BowlKind, c: Condition) -> usize {
    match c {
        Condition::Color => kind.color.index(),
        Condition::Size => kind.size.index(),
        Condition::Shape => kind.shape.index(),
    }
}

/// The features (and checks their values) that the adjectives of `text` name about a bowl
/// (adjectives of the carried object are distractors, see [`bowl_words`]).
fn named_features(text: &str, kind: BowlKind) -> Features {
    let adj = adjectives();
    let mut f = Features::NONE;
    for w in bowl_words(text) {
        if let Some(&(c, v)) = adj.get(w) {
            assert!(!f.contains(c), "`{text}` names {} twice", c.name());
            assert_eq!(
                v,
                value(kind, c),
                "`{text}` names the wrong {} for {kind}",
                c.name()
            );
            f.insert(c);
        }
    }
    f
}

#[test]
fn every_word_is_in_the_glove_subset() {
    let glove = glove_vocab();
    let missing: Vec<String> = vocabulary()
        .into_iter()
        .filter(|w| !glove.contains(w))
        .collect();
    assert!(
        missing.is_empty(),
        "missing from assets/glove/vocab.txt: {missing:?}"
    );
    for w in vocabulary() {
        assert!(
            !w.is_empty() && w.bytes().all(|b| b.is_ascii_lowercase()),
            "`{w}` is not a lowercase ASCII word"
        );
    }
}

#[test]
fn generated_words_are_in_the_vocabulary_and_well_formed() {
    let vocab = vocabulary();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for i in 0..4000 {
        let kind = BowlKind::ALL[rng.random_range(0..20)];
        let features = Features::subsets()[rng.random_range(0..8)];
        let split = if i % 2 == 0 {
            Split::Train
        } else {
            Split::HeldOut
        };
        let s = describe_kind(kind, features, split, &mut rng);
        assert!(!s.text.starts_with(' ') && !s.text.ends_with(' ') && !s.text.contains("  "));
        for w in s.text.split(' ') {
            assert!(
                vocab.contains(w),
                "`{w}` of `{}` not in vocabulary()",
                s.text
            );
        }
        assert_eq!(named_features(&s.text, kind), features, "{}", s.text);
        assert_eq!(s.features, features);
    }
}

#[test]
fn minimal_naming_identifies_the_target_and_nothing_smaller_does() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut sizes_seen = [0usize; 4];
    for seed in 0..3000u64 {
        // Random distinct kinds, 1..=6 bowls (covers one-bowl scenes and six-bowl ones).
        let n = 1 + (seed as usize % 6);
        let mut all = BowlKind::ALL.to_vec();
        for i in 0..n {
            let j = rng.random_range(i..all.len());
            all.swap(i, j);
        }
        let kinds = &all[..n];
        let target = rng.random_range(0..n);
        let s = describe(kinds, target, None, Split::Train, &mut rng).unwrap();
        let f = s.features;
        assert!(f.identifies(kinds, target), "{kinds:?} {target} {f:?}");
        for g in Features::subsets() {
            if g.len() < f.len() {
                assert!(
                    !g.identifies(kinds, target),
                    "{g:?} is smaller than {f:?} and works"
                );
            }
        }
        assert!(minimal_feature_sets(kinds, target).contains(&f));
        assert_eq!(named_features(&s.text, kinds[target]), f, "{}", s.text);
        sizes_seen[f.len()] += 1;
    }
    // Every size of minimal set occurs (0 only in one-bowl scenes).
    assert!(sizes_seen.iter().all(|&c| c > 0), "{sizes_seen:?}");
}

#[test]
fn ties_are_broken_at_random_and_seeded() {
    // Target large red round among small red round and large blue round: every single
    // feature is shared with another bowl, and of the pairs only {size, colour} is unique.
    let t = BowlKind::new(Size::Large, Shape::Round, Color::Red);
    let kinds = [
        t,
        BowlKind::new(Size::Small, Shape::Round, Color::Red),
        BowlKind::new(Size::Large, Shape::Round, Color::Blue),
    ];
    assert_eq!(
        minimal_feature_sets(&kinds, 0),
        vec![Features {
            size: true,
            shape: false,
            color: true
        }]
    );
    // Two single features identify: shape and colour.
    let kinds = [
        t,
        BowlKind::new(Size::Large, Shape::Square, Color::Blue),
        BowlKind::new(Size::Small, Shape::Square, Color::Green),
    ];
    let sets = minimal_feature_sets(&kinds, 0);
    assert_eq!(
        sets,
        vec![
            Features::only(Condition::Shape),
            Features::only(Condition::Color)
        ]
    );
    let mut seen = BTreeSet::new();
    for seed in 0..64 {
        let a = describe(
            &kinds,
            0,
            None,
            Split::Train,
            &mut ChaCha8Rng::seed_from_u64(seed),
        )
        .unwrap();
        let b = describe(
            &kinds,
            0,
            None,
            Split::Train,
            &mut ChaCha8Rng::seed_from_u64(seed),
        )
        .unwrap();
        assert_eq!(a, b, "not deterministic in the seed");
        seen.insert(a.features);
    }
    assert_eq!(seen.len(), 2, "both minimal sets should be drawn: {seen:?}");
}

#[test]
fn conditioned_scenes_name_only_the_condition_feature() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for seed in 0..600u64 {
        let c = Condition::ALL[seed as usize % 3];
        let scene = sample_scene(seed, &SceneSpec::conditioned(c)).unwrap();
        let kinds = scene.kinds();
        for split in [Split::Train, Split::HeldOut] {
            let s = describe(&kinds, scene.target, Some(c), split, &mut rng).unwrap();
            assert_eq!(s.features, Features::only(c));
            assert_eq!(
                named_features(&s.text, kinds[scene.target]),
                Features::only(c),
                "{}",
                s.text
            );
        }
    }
    // A condition that does not hold is an error, as is a bad target.
    let kinds = [
        BowlKind::new(Size::Large, Shape::Round, Color::Red),
        BowlKind::new(Size::Large, Shape::Square, Color::Blue),
    ];
    assert!(describe(&kinds, 0, Some(Condition::Size), Split::Train, &mut rng).is_err());
    assert!(describe(&kinds, 2, None, Split::Train, &mut rng).is_err());
    let dup = [kinds[0], kinds[0]];
    assert!(describe(&dup, 0, None, Split::Train, &mut rng).is_err());
}

#[test]
fn absent_kind_commands_match_no_bowl() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for seed in 0..500u64 {
        let (scene, absent) = mpn_sim::sample_invalid_scene(seed, &SceneSpec::default()).unwrap();
        let kinds = scene.kinds();
        let s = describe_absent(&kinds, absent, Split::Train, &mut rng).unwrap();
        assert!(!s.features.is_empty());
        for k in &kinds {
            assert!(!s.features.agree(*k, absent), "`{}` matches {k}", s.text);
        }
        assert_eq!(named_features(&s.text, absent), s.features, "{}", s.text);
        assert!(describe_absent(&kinds, kinds[0], Split::Train, &mut rng).is_err());
    }
}

#[test]
fn train_sentences_never_use_held_out_words_and_held_out_ones_always_do() {
    let held = held_out_words();
    for w in ["scarlet", "emerald", "circular", "quadrilateral", "huge"] {
        assert!(held.contains(w), "{w}");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut held_templates = 0;
    for i in 0..20_000 {
        let kind = BowlKind::ALL[i % 20];
        let features = Features::subsets()[(i / 20) % 8];
        let s = describe_kind(kind, features, Split::Train, &mut rng);
        assert!(!TEMPLATES[s.template].held_out, "{}", s.text);
        for w in s.text.split(' ') {
            assert!(
                !held.contains(w),
                "train sentence `{}` uses held-out `{w}`",
                s.text
            );
        }
        let h = describe_kind(kind, features, Split::HeldOut, &mut rng);
        let uses_word = h.text.split(' ').any(|w| held.contains(w));
        assert!(
            uses_word || TEMPLATES[h.template].held_out,
            "`{}` is not held out",
            h.text
        );
        held_templates += TEMPLATES[h.template].held_out as usize;
    }
    assert!(held_templates > 0);
    // Exhaustively for one full description: every train sentence is held-out free.
    let kind = BowlKind::new(Size::Large, Shape::Square, Color::Red);
    for_each_sentence(kind, Features::ALL, Split::Train, |s| {
        assert!(s.split(' ').all(|w| !held.contains(w)), "{s}");
    });
}

#[test]
fn enumeration_matches_the_generator() {
    let kind = BowlKind::new(Size::Small, Shape::Round, Color::Green);
    for split in [Split::Train, Split::HeldOut] {
        let f = Features::only(Condition::Shape);
        let mut all = HashSet::new();
        for_each_sentence(kind, f, split, |s| {
            all.insert(s.to_string());
        });
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut drawn = HashSet::new();
        for _ in 0..20_000 {
            let s = describe_kind_styled(kind, f, split, Style::Plain, &mut rng);
            assert!(
                all.contains(&s.text),
                "{split:?}: `{}` not enumerated",
                s.text
            );
            drawn.insert(s.text);
        }
        // The draws cover a good part of the space (uniform-ish sampling).
        assert!(
            drawn.len() * 4 > all.len().min(20_000),
            "{} of {}",
            drawn.len(),
            all.len()
        );
    }
}

/// Counts the distinct train sentences over the whole scenario space: every template,
/// synonym and phrase form, for every feature set and every value of the named features
/// (54 descriptions). Sentences of different descriptions differ (their adjectives, which
/// no other slot or template uses, name different feature values), so the total is the
/// sum of the per-description counts; those are counted on 64-bit hashes, so each is a
/// lower bound.
#[test]
fn at_least_180k_unique_train_sentences() {
    let adj = adjectives();
    let mut others: Vec<&str> = TEMPLATES.iter().flat_map(|t| t.text.split(' ')).collect();
    for l in [
        MOVE_VERBS,
        DROP_VERBS,
        PUT_VERBS,
        CARRY_VERBS,
        OBJECTS,
        NOUNS,
    ] {
        others.extend(l.words());
    }
    others.extend(["that", "is", "and"]);
    for w in others {
        assert!(
            !adj.contains_key(w),
            "`{w}` is an adjective and another word"
        );
    }
    let mut descriptions = BTreeSet::new();
    let (mut distinct, mut emitted) = (0usize, 0usize);
    let mut hashes: Vec<u64> = Vec::new();
    for kind in BowlKind::ALL {
        for f in Features::subsets() {
            // Only the named feature values matter: visit each description once.
            let key: Vec<(usize, usize)> = f.iter().map(|c| (c as usize, value(kind, c))).collect();
            if !descriptions.insert((f, key)) {
                continue;
            }
            hashes.clear();
            for_each_sentence(kind, f, Split::Train, |s| {
                let mut h = DefaultHasher::new();
                s.hash(&mut h);
                hashes.push(h.finish());
            });
            emitted += hashes.len();
            hashes.sort_unstable();
            hashes.dedup();
            distinct += hashes.len();
        }
    }
    assert_eq!(descriptions.len(), 1 + 5 + 2 + 2 + 10 + 10 + 4 + 20);
    eprintln!(
        "distinct train sentences: {distinct} ({emitted} emitted over {} descriptions, {} train templates)",
        descriptions.len(),
        TEMPLATES.iter().filter(|t| !t.held_out).count()
    );
    assert!(distinct >= 180_000, "only {distinct} distinct sentences");
}

#[test]
fn the_new_forms_appear_in_both_splits_as_specified() {
    use mpn_data::instruct::{COLOR_MODIFIERS, PREFIXES, SUFFIXES};
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let held = held_out_words();
    let mut seen: HashMap<(Split, &str), usize> = HashMap::new();
    let mut count = |split: Split, key: &'static str| *seen.entry((split, key)).or_default() += 1;
    for i in 0..20_000 {
        let kind = BowlKind::ALL[i % 20];
        let features = Features::subsets()[1 + (i / 20) % 7];
        for split in [Split::Train, Split::HeldOut] {
            let s = describe_kind(kind, features, split, &mut rng).text;
            let words: Vec<&str> = s.split(' ').collect();
            let has = |l: &mpn_data::instruct::Lexicon| {
                l.words().any(|entry| {
                    s.starts_with(entry) || s.ends_with(entry) || words.contains(&entry)
                })
            };
            if PREFIXES.words().any(|p| s.starts_with(&format!("{p} "))) {
                count(split, "prefix");
            }
            if SUFFIXES.words().any(|p| s.ends_with(&format!(" {p}"))) {
                count(split, "suffix");
            }
            if has(&COLOR_MODIFIERS) {
                count(split, "color modifier");
            }
            if bowl_words(&s).len() < words.len() - 1 {
                count(split, "object adjective");
            }
            for w in &words {
                match *w {
                    "bigger" | "smaller" | "tinier" | "larger" => count(split, "comparative"),
                    "biggest" | "tiniest" => count(split, "train superlative"),
                    "largest" | "smallest" => count(split, "held-out superlative"),
                    _ => {}
                }
            }
            if split == Split::Train {
                assert!(!words.iter().any(|w| held.contains(*w)), "{s}");
            }
        }
    }
    for key in [
        "prefix",
        "suffix",
        "color modifier",
        "object adjective",
        "comparative",
        "train superlative",
    ] {
        for split in [Split::Train, Split::HeldOut] {
            assert!(
                seen.get(&(split, key)).copied().unwrap_or(0) > 50,
                "{key} in {split:?}: {seen:?}"
            );
        }
    }
    assert_eq!(seen.get(&(Split::Train, "held-out superlative")), None);
    assert!(seen[&(Split::HeldOut, "held-out superlative")] > 50);
}
