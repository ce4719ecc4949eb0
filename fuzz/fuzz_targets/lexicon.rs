//! Arbitrary bytes as a grounded lexicon file (`mpn_lexicon::GroundedLexicon::extend_from_tsv`,
//! what `Language::load` reads from `assets/lexicon/`), then every entry's feature vector.
//! Must never panic: a malformed file is an error naming the file and line, and every
//! accepted entry gives finite features.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use mpn_lexicon::{GroundedLexicon, Grounding};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let mut lex = GroundedLexicon::default();
    match lex.extend_from_tsv(&text, Path::new("fuzz.tsv"), true) {
        Err(e) => assert!(e.to_string().contains("fuzz.tsv"), "{e}"),
        Ok(()) => {
            let g = Grounding {
                anchors: vec![[215, 40, 40], [40, 80, 215]],
                scale: 4.0,
            };
            for w in lex.words() {
                let f = g.features(lex.get(w));
                assert!(f.iter().all(|v| v.is_finite()), "{w}: {f:?}");
            }
        }
    }
});
