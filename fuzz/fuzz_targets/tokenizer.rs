//! Arbitrary bytes → UTF-8 → the tokenizer path of `xtask run` for typed sentences
//! (`mpn_train::vocab::Language::encode` over the shipped GloVe subset), plus the raw
//! `mpn_lang::Tokenizer` with other settings. Must never panic; every `Ok` encoding must
//! satisfy the documented invariants.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mpn_lang::{Encoding, Glove, Tokenizer, TokenizerConfig, UnkVector};
use mpn_train::vocab::{Language, LanguageSpec};

struct Fixture {
    /// What `run` and `MpnPolicy` use: the default spec (shipped vectors, l_s = 15).
    language: Language,
    /// The same vocabulary with other settings: l_s = 1 without lowercasing, l_s = 64.
    tokenizers: Vec<Tokenizer>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let glove = Glove::load_default().expect("shipped GloVe subset loads");
        let cfgs = [
            TokenizerConfig {
                sentence_len: 1,
                lowercase: false,
                unk_vector: UnkVector::Zero,
            },
            TokenizerConfig {
                sentence_len: 64,
                lowercase: true,
                unk_vector: UnkVector::Mean,
            },
        ];
        Fixture {
            language: Language::load(&LanguageSpec::default()).expect("default language loads"),
            tokenizers: cfgs
                .iter()
                .map(|c| Tokenizer::new(&glove, c).expect("tokenizer builds"))
                .collect(),
        }
    })
}

fn check(e: &Encoding, sentence_len: usize, vocab_size: Option<usize>) {
    assert_eq!(e.ids.len(), sentence_len, "ids are padded/truncated to l_s");
    assert!(e.n_tokens <= sentence_len);
    assert!(
        e.ids[e.n_tokens..]
            .iter()
            .all(|&id| id == Tokenizer::PAD_ID),
        "only <pad> after the real tokens: {e:?}"
    );
    assert!(!e.truncated || e.n_tokens == sentence_len);
    assert!(e.unknown_words.len() <= e.n_tokens);
    if let Some(v) = vocab_size {
        assert!(e.ids.iter().all(|&id| (id as usize) < v), "id out of range");
    }
}

fuzz_target!(|data: &[u8]| {
    let f = fixture();
    let lossy = String::from_utf8_lossy(data);
    let mut inputs = vec![lossy.as_ref()];
    // Also the exact bytes cut at the first invalid sequence (valid UTF-8 as typed).
    let valid = match std::str::from_utf8(data) {
        Ok(s) => s,
        Err(e) => std::str::from_utf8(&data[..e.valid_up_to()]).unwrap_or(""),
    };
    if valid != lossy {
        inputs.push(valid);
    }
    for s in inputs {
        if let Ok(e) = f.language.encode(s) {
            check(&e, f.language.sentence_len(), None);
        }
        for t in &f.tokenizers {
            if let Ok(e) = t.encode(s) {
                check(&e, t.sentence_len(), Some(t.vocab_size()));
                let _ = t.decode(&e.ids);
            }
        }
    }
});
