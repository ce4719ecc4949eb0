//! The tokenizer: round trips, unknown words, truncation, hostile input, serialisation.

use crate::{glove, tokenizer};
use candle_core::Device;
use mpn_lang::{Error, GloveSource, Tokenizer, TokenizerConfig, UnkVector, MAX_SENTENCE_BYTES};
use proptest::prelude::*;

#[test]
fn round_trip_of_in_vocabulary_sentences() {
    let t = tokenizer();
    for s in [
        "put the red cube into the bowl",
        "drop it in the small green basin please",
        "move towards the large round container",
    ] {
        let e = t.encode(s).unwrap();
        assert_eq!(t.decode(&e.ids), s);
        assert_eq!(e.n_tokens, s.split_whitespace().count());
        assert!(e.unknown_words.is_empty() && !e.truncated);
        assert_eq!(e.ids.len(), 15);
        assert!(e.ids[e.n_tokens..].iter().all(|&i| i == Tokenizer::PAD_ID));
    }
}

#[test]
fn case_unicode_and_punctuation_are_normalised() {
    let t = tokenizer();
    let e = t.encode("Put the RED cube,\tplease!").unwrap();
    assert_eq!(t.decode(&e.ids), "put the red cube , please !");
    // NFKC: full-width letters and the "ﬁ" ligature become ASCII.
    let wide = t.encode("ＰＵＴ the ﬁne cube").unwrap();
    assert_eq!(t.decode(&wide.ids), "put the fine cube");
}

#[test]
fn unknown_words_are_reported_as_written() {
    let t = tokenizer();
    let e = t.encode("Move the Zorblax into the quxbowl").unwrap();
    assert_eq!(e.unknown_words, vec!["Zorblax", "quxbowl"]);
    assert_eq!(e.ids[2], Tokenizer::UNK_ID);
    assert_eq!(t.decode(&e.ids), "move the <unk> into the <unk>");
}

#[test]
fn long_sentences_are_truncated() {
    let t = tokenizer();
    let s = "put the red cube into the bowl ".repeat(6);
    let e = t.encode(&s).unwrap();
    assert!(e.truncated);
    assert_eq!((e.ids.len(), e.n_tokens), (15, 15));
    assert_eq!(
        t.decode(&e.ids),
        "put the red cube into the bowl put the red cube into the bowl put"
    );
    let exact = "a b c d e f g h i j k l m n o";
    let e = t.encode(exact).unwrap();
    assert!(!e.truncated && e.n_tokens == 15);
}

#[test]
fn hostile_sentences_have_documented_fallbacks() {
    let t = tokenizer();
    for s in [
        "",
        "   ",
        "\t\n\r ",
        "\u{0}\u{7}\u{1b}[31m",
        "\u{200b}\u{feff}",
    ] {
        let e = t.encode(s).unwrap();
        assert!(
            e.n_tokens == 0 || e.ids[..e.n_tokens].iter().all(|&i| i != Tokenizer::PAD_ID),
            "{s:?}: {e:?}"
        );
        assert_eq!(e.ids.len(), 15);
    }
    assert_eq!(t.encode("").unwrap().n_tokens, 0);
    assert!(t
        .encode("\u{0}\u{1}\u{2}")
        .unwrap()
        .ids
        .iter()
        .all(|&i| i == 0));
    let emoji = t.encode("🤖 put 🔴 cube 🥣").unwrap();
    assert_eq!(emoji.unknown_words, vec!["🤖", "🔴", "🥣"]);
    let unknown = t.encode("qwzx vbnmq zzzyx").unwrap();
    assert_eq!(unknown.n_tokens, 3);
    assert!(unknown.ids[..3].iter().all(|&i| i == Tokenizer::UNK_ID));
    let huge = "bowl ".repeat(10_000);
    let e = t.encode(&huge).unwrap();
    assert!(e.truncated && e.n_tokens == 15);
    let too_big = "a".repeat(MAX_SENTENCE_BYTES + 1);
    assert!(matches!(
        t.encode(&too_big),
        Err(Error::SentenceTooLong { .. })
    ));
}

#[test]
fn batches_become_id_tensors() {
    let t = tokenizer();
    let (ids, encs) = t
        .encode_batch_tensor(&["put the cube", "", "drop it"], &Device::Cpu)
        .unwrap();
    assert_eq!(ids.dims(), &[3, 15]);
    assert_eq!(ids.dtype(), candle_core::DType::U32);
    let rows = ids.to_vec2::<u32>().unwrap();
    for (r, e) in rows.iter().zip(&encs) {
        assert_eq!(r, &e.ids);
    }
}

#[test]
fn config_and_source_rebuild_the_same_tokenizer() {
    let cfg = TokenizerConfig {
        sentence_len: 9,
        lowercase: true,
        unk_vector: UnkVector::Mean,
    };
    let json = serde_json::to_string(&(GloveSource::default_subset(), &cfg)).unwrap();
    let (src, cfg2): (GloveSource, TokenizerConfig) = serde_json::from_str(&json).unwrap();
    assert_eq!(cfg2, cfg);
    let g = src.load().unwrap();
    let a = Tokenizer::new(glove(), &cfg).unwrap();
    let b = Tokenizer::new(&g, &cfg2).unwrap();
    assert_eq!(a.fingerprint(), b.fingerprint());
    for s in ["put the red cube in the bowl", "weird ✨ input, ok?"] {
        assert_eq!(a.encode(s).unwrap(), b.encode(s).unwrap());
    }
    // Defaults fill missing fields.
    let minimal: TokenizerConfig = serde_json::from_str(r#"{"sentence_len": 15}"#).unwrap();
    assert_eq!(minimal, TokenizerConfig::default());
    assert!(Tokenizer::new(
        glove(),
        &TokenizerConfig {
            sentence_len: 0,
            ..cfg
        }
    )
    .is_err());
}

#[test]
fn embedding_rows_follow_the_ids() {
    let t = tokenizer();
    let m = t.embedding_matrix(glove(), &Device::Cpu).unwrap();
    assert_eq!(m.dims(), &[t.vocab_size(), 50]);
    let id = t.token_to_id("red").unwrap() as usize;
    let row = m.get(id).unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(row, glove().vector("red").unwrap());
    let pad = m
        .get(0)
        .unwrap()
        .abs()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let unk = m
        .get(1)
        .unwrap()
        .abs()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert_eq!((pad, unk), (0.0, 0.0), "default <unk> vector is zero");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    #[test]
    fn any_string_encodes_without_panic(s in any::<String>()) {
        check_invariants(&s)?;
    }

    #[test]
    fn wordy_strings_encode_without_panic(
        words in prop::collection::vec("[a-zA-Z\u{e0}-\u{ff}\u{1f300}-\u{1f5ff}.,!?'-]{0,12}", 0..40),
        sep in "[ \t\n\u{0}\u{85}\u{a0}\u{2028}]{1,3}",
    ) {
        check_invariants(&words.join(&sep))?;
    }
}

fn check_invariants(s: &str) -> Result<(), TestCaseError> {
    let t = tokenizer();
    let e = t
        .encode(s)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(e.ids.len(), 15);
    prop_assert!(e.n_tokens <= 15);
    prop_assert!(e.ids.iter().all(|&i| (i as usize) < t.vocab_size()));
    prop_assert!(e.ids[e.n_tokens..].iter().all(|&i| i == Tokenizer::PAD_ID));
    prop_assert!(e.ids[..e.n_tokens].iter().all(|&i| i != Tokenizer::PAD_ID));
    let unk = e.ids[..e.n_tokens]
        .iter()
        .filter(|&&i| i == Tokenizer::UNK_ID)
        .count();
    prop_assert_eq!(unk, e.unknown_words.len());
    Ok(())
}
