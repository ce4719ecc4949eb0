//! Comparative and superlative forms of the size words, from the grounded lexicon
//! ([`mpn_lexicon::GroundedLexicon::shipped`], built from WordNet's exception lists and
//! regular -er/-est morphology), so the generator's degree forms come from the lexicon
//! rather than a hand list. Only words of the GloVe subset are used, so every generated
//! sentence reads the same under plain and grounded word vectors.

use mpn_lexicon::{Degree, GroundedLexicon};

/// A degree form of a base word.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct DegreeForm {
    /// The inflected word (`bigger`).
    pub word: &'static str,
    /// Its lemma (`big`).
    pub base: &'static str,
    /// Superlative (`biggest`) rather than comparative (`bigger`).
    pub superlative: bool,
}

/// Every comparative and superlative of the lexicon that GloVe has, sorted by word.
pub(crate) fn degree_forms() -> Vec<DegreeForm> {
    let lex = GroundedLexicon::shipped();
    lex.words()
        .filter_map(|w| {
            let e = lex.get(w)?;
            let superlative = match e.degree? {
                Degree::Comparative => false,
                Degree::Superlative => true,
                Degree::Positive => return None,
            };
            e.in_glove.then_some(DegreeForm {
                word: w,
                base: e.base.as_str(),
                superlative,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lexicon_lists_the_regular_and_irregular_size_forms() {
        let forms = degree_forms();
        let has = |w: &str, b: &str, sup: bool| {
            forms
                .iter()
                .any(|f| f.word == w && f.base == b && f.superlative == sup)
        };
        assert!(has("bigger", "big", false));
        assert!(has("smallest", "small", true));
        assert!(has("tinier", "tiny", false));
    }
}
