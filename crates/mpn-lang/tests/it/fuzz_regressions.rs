//! Inputs found while fuzzing (`fuzz/`, target `checkpoint`): a `config.json` whose
//! `language.tokenizer.sentence_len` was 100,000,000,000 loaded, and the first `encode`
//! then tried to allocate that many ids (an out-of-memory abort, not an error). The input
//! in the fuzz target's format is `fuzz/seeds/checkpoint/regression-huge-sentence-len`.

use mpn_lang::{Error, Tokenizer, TokenizerConfig, MAX_SENTENCE_LEN};

fn with_len(sentence_len: usize) -> mpn_lang::Result<Tokenizer> {
    Tokenizer::new(
        crate::glove(),
        &TokenizerConfig {
            sentence_len,
            ..TokenizerConfig::default()
        },
    )
}

#[test]
fn a_huge_sentence_len_is_a_config_error() {
    for len in [MAX_SENTENCE_LEN + 1, 100_000_000_000, usize::MAX] {
        match with_len(len) {
            Err(Error::InvalidConfig { field, .. }) => assert_eq!(field, "sentence_len"),
            other => panic!("sentence_len {len}: {:?}", other.map(|_| ())),
        }
    }
}

#[test]
fn the_largest_sentence_len_still_encodes() {
    let t = with_len(MAX_SENTENCE_LEN).unwrap();
    let e = t.encode("put the red cube into the bowl.").unwrap();
    assert_eq!(e.ids.len(), MAX_SENTENCE_LEN);
    assert_eq!(e.n_tokens, 8);
}
