//! Integration tests of `mpn-lang`, on the shipped GloVe subset.

mod encoder;
mod fuzz_regressions;
mod glove;
mod tokenizer;

use mpn_lang::{Glove, Tokenizer, TokenizerConfig};
use std::sync::OnceLock;

/// The shipped subset, loaded once.
pub fn glove() -> &'static Glove {
    static G: OnceLock<Glove> = OnceLock::new();
    G.get_or_init(|| Glove::load_default().expect("assets/glove/ must load"))
}

/// The default tokenizer (l_s = 15) over the shipped subset, built once.
pub fn tokenizer() -> &'static Tokenizer {
    static T: OnceLock<Tokenizer> = OnceLock::new();
    T.get_or_init(|| Tokenizer::new(glove(), &TokenizerConfig::default()).unwrap())
}
