//! Arbitrary bytes → a typed command through everything `xtask run` does to it before the
//! network: `mpn_eval::normalize_sentence`, the grounded-vector `Language::encode` with typo
//! correction (`mpn_lang::Corrector`), the reading of its words (`mpn_eval::parse_target`,
//! `unknown_feature_words`, `near_feature_words`) and the generator's misspeller. Must
//! never panic; corrections must map unknown words to vocabulary words.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mpn_train::vocab::{Language, LanguageSpec, Vectors};
use rand::SeedableRng;

fn language() -> &'static Language {
    static L: OnceLock<Language> = OnceLock::new();
    L.get_or_init(|| {
        let spec = LanguageSpec {
            vectors: Vectors::Grounded,
            ..LanguageSpec::default()
        };
        Language::load(&spec).expect("grounded language loads")
    })
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let lang = language();
    if let Ok(e) = lang.encode(&text) {
        assert_eq!(e.ids.len(), lang.sentence_len());
        for c in &e.corrections {
            assert!(lang.knows(&c.to), "corrected to a non-word: {c:?}");
            assert!(!lang.knows(&c.from), "a real word was corrected: {c:?}");
        }
    }
    let Ok(s) = mpn_eval::normalize_sentence(&text) else {
        return;
    };
    let named = mpn_eval::parse_target(&s);
    assert!(named.words.iter().all(|r| !r.values.is_empty()));
    let words: Vec<String> = s.split(' ').map(str::to_string).collect();
    let _ = mpn_eval::unknown_feature_words(&s, &words);
    if let Some(w) = words.first() {
        let _ = mpn_eval::near_feature_words(w);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(data.len() as u64);
        if let Some(t) = mpn_data::instruct::misspell(w, &mut rng) {
            assert!(!mpn_data::instruct::known_words().contains(t.as_str()));
        }
    }
});
