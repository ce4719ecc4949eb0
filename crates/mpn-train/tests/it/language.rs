//! The language side of the shipped presets: grounded vectors resolve every held-out
//! feature word, typo correction round-trips over the real vocabulary and never touches a
//! real word, and long sentences report what they drop.

use mpn_data::instruct::{held_out_words, known_words, vocabulary};
use mpn_lang::ColourMetric;
use mpn_train::similarity::heldout_similarity;
use mpn_train::vocab::{GroundedSpec, Language, LanguageSpec, Vectors};

fn language(vectors: Vectors) -> Language {
    language_with(vectors, ColourMetric::Chromatic)
}

fn language_with(vectors: Vectors, colour: ColourMetric) -> Language {
    let spec = LanguageSpec {
        vectors,
        grounded: GroundedSpec {
            colour,
            ..GroundedSpec::default()
        },
        ..LanguageSpec::default()
    };
    Language::load(&spec).unwrap()
}

#[test]
fn grounded_vectors_put_every_held_out_feature_word_nearest_its_own_class() {
    for colour in [ColourMetric::Full, ColourMetric::Chromatic] {
        let lang = language_with(Vectors::Grounded, colour);
        let grounded = heldout_similarity(lang.vectors()).unwrap();
        let missed: Vec<&str> = grounded
            .words
            .iter()
            .filter(|w| !w.resolvable)
            .map(|w| w.word.as_str())
            .collect();
        assert!(
            missed.is_empty(),
            "{colour:?}: grounded vectors misplace {missed:?}"
        );
    }
    // Plain GloVe does not (the reason for the grounded part).
    let plain = heldout_similarity(language(Vectors::Glove).vectors()).unwrap();
    assert!(
        plain.resolvable < plain.total,
        "{} of {}",
        plain.resolvable,
        plain.total
    );
}

#[test]
fn typos_are_corrected_and_real_words_never_are() {
    let lang = language(Vectors::Grounded);
    let id = |s: &str| lang.encode(s).unwrap();
    for (typo, word) in [
        ("pinkk", "pink"),
        ("yelow", "yellow"),
        ("bluue", "blue"),
        ("sqaure", "square"),
        ("rond", "round"),
        ("lagre", "large"),
        ("saphire", "sapphire"),
        ("emrald", "emerald"),
        ("minature", "miniature"),
        ("circluar", "circular"),
        ("quadrilatral", "quadrilateral"),
        ("smal", "small"),
        ("crimsn", "crimson"),
        ("bowll", "bowl"),
        ("rnd", "red"),
        ("grean", "green"),
        ("purpel", "purple"),
    ] {
        let e = id(&format!("put it in the {typo} bowl"));
        assert_eq!(
            e.ids,
            id(&format!("put it in the {word} bowl")).ids,
            "{typo} → {:?}",
            e.corrections
        );
        assert_eq!(e.corrections.len(), 1, "{typo}");
        assert!(e.unknown_words.is_empty());
    }
    // Every word the generator writes and every held-out word is real: never corrected.
    for w in vocabulary().iter().chain(held_out_words().iter()) {
        let e = id(&format!("the {w} bowl"));
        assert!(
            e.corrections.is_empty(),
            "{w} was corrected: {:?}",
            e.corrections
        );
    }
    // Nor is any other vocabulary word (a sample across the frequency range).
    for w in known_words().iter().step_by(97).take(500) {
        if w.chars().all(|c| c.is_ascii_lowercase()) {
            let e = id(w);
            assert!(e.corrections.is_empty(), "{w}: {:?}", e.corrections);
        }
    }
}

#[test]
fn words_past_the_sentence_length_are_reported() {
    let lang = language(Vectors::Grounded);
    let long = format!("{} the pink bowl", "please ".repeat(lang.sentence_len()));
    let e = lang.encode(&long).unwrap();
    assert!(e.truncated);
    assert_eq!(
        e.dropped_words,
        ["please", "please", "the", "pink", "bowl"][2..]
    );
}
