//! Grounded word vectors: GloVe concatenated with the grounded features of
//! [`mpn_lexicon`] (what the XKCD colour survey and WordNet say a word means).
//!
//! [`ground`] turns a [`Glove`] into one whose every vector is `[glove ; scale · g(word)]`
//! (see [`mpn_lexicon::Grounding`]), zero where the lexicon is silent; words the lexicon
//! knows but GloVe lacks are added with a zero GloVe part. Nothing here knows the task's
//! classes: the lexicons decide what a word means.

use mpn_lexicon::{grounded_dim, GroundedLexicon, Grounding};

use crate::glove::Glove;
use crate::{Error, Result};

/// `glove` with every vector extended by its grounded part (see the module docs), plus the
/// lexicon's words GloVe lacks (zero GloVe part), appended in sorted order.
pub fn ground(glove: &Glove, lexicon: &GroundedLexicon, grounding: &Grounding) -> Result<Glove> {
    if !(grounding.scale.is_finite() && grounding.scale > 0.0) {
        return Err(Error::InvalidConfig {
            field: "grounded.scale",
            reason: format!("{} must be finite and > 0", grounding.scale),
        });
    }
    let d = glove.dim();
    let gd = grounded_dim(grounding.anchors.len());
    let extra: Vec<&str> = lexicon
        .words()
        .filter(|w| glove.index_of(w).is_none())
        .collect();
    let n = glove.len() + extra.len();
    let mut words = Vec::with_capacity(n);
    let mut vectors = Vec::with_capacity(n * (d + gd));
    for (i, w) in glove.words().iter().enumerate() {
        words.push(w.clone());
        vectors.extend_from_slice(glove.row(i));
        vectors.extend(grounding.features(lexicon.get(w)));
    }
    for w in extra {
        words.push(w.to_string());
        vectors.extend(std::iter::repeat_n(0f32, d));
        vectors.extend(grounding.features(lexicon.get(w)));
    }
    Glove::from_parts(words, vectors, d + gd)
}
