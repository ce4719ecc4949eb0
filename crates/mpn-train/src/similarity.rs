//! How far the word vectors alone carry a held-out feature synonym: for every held-out
//! colour, size and shape word of the instruction generator, the mean cosine similarity to
//! each class's *training* synonyms, and whether its own class is the nearest. A word whose
//! vector is nearer another class's training words cannot be resolved by a network that
//! reads only these vectors and never saw the word; this bounds `heldout_words`.

use mpn_data::instruct::{color_words, shape_words, size_words, Lexicon};
use mpn_lang::Glove;
use mpn_sim::{Color, Shape, Size};
use serde::Serialize;

use crate::{Result, TrainError};

/// Similarity of one held-out word to one class.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassSimilarity {
    /// The class (`red`, `large`, `round`, …).
    pub class: String,
    /// Mean cosine similarity to the class's training synonyms.
    pub mean: f64,
    /// Highest cosine similarity to one of them.
    pub max: f64,
}

/// One held-out word.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WordSimilarity {
    /// `color`, `size` or `shape`.
    pub attribute: &'static str,
    /// The held-out word.
    pub word: String,
    /// Its class.
    pub class: String,
    /// The class with the highest mean similarity.
    pub nearest_by_mean: String,
    /// `nearest_by_mean == class`.
    pub resolvable: bool,
    /// Per class, in class order.
    pub similarity: Vec<ClassSimilarity>,
}

/// The measure over every held-out feature word.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimilarityReport {
    /// Words whose own class is nearest.
    pub resolvable: usize,
    /// Held-out feature words.
    pub total: usize,
    /// Per word.
    pub words: Vec<WordSimilarity>,
}

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum();
    let na: f64 = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    dot / (na * nb).max(1e-12)
}

/// The feature classes of the generator, per attribute.
fn attributes() -> Vec<(&'static str, Vec<(&'static str, Lexicon)>)> {
    vec![
        (
            "color",
            Color::ALL
                .iter()
                .map(|c| (c.name(), color_words(*c)))
                .collect(),
        ),
        (
            "size",
            Size::ALL
                .iter()
                .map(|s| (s.name(), size_words(*s)))
                .collect(),
        ),
        (
            "shape",
            Shape::ALL
                .iter()
                .map(|s| (s.name(), shape_words(*s)))
                .collect(),
        ),
    ]
}

/// Measures `vectors` (plain or grounded) on the generator's held-out feature words.
pub fn heldout_similarity(vectors: &Glove) -> Result<SimilarityReport> {
    let vec_of = |w: &str| {
        vectors
            .vector(w)
            .ok_or_else(|| TrainError::InvalidArgument {
                what: "vectors",
                message: format!("`{w}` is not in the word vectors"),
            })
    };
    let mut words = Vec::new();
    for (attribute, classes) in attributes() {
        for (class, lexicon) in &classes {
            for &word in lexicon.held_out {
                let v = vec_of(word)?;
                let mut similarity = Vec::new();
                for (other, lex) in &classes {
                    let sims = lex
                        .train
                        .iter()
                        .map(|w| Ok(cosine(v, vec_of(w)?)))
                        .collect::<Result<Vec<f64>>>()?;
                    similarity.push(ClassSimilarity {
                        class: other.to_string(),
                        mean: sims.iter().sum::<f64>() / sims.len().max(1) as f64,
                        max: sims.iter().copied().fold(f64::MIN, f64::max),
                    });
                }
                let nearest_by_mean = similarity
                    .iter()
                    .max_by(|a, b| a.mean.total_cmp(&b.mean))
                    .map(|c| c.class.clone())
                    .unwrap_or_default();
                words.push(WordSimilarity {
                    attribute,
                    word: word.to_string(),
                    class: class.to_string(),
                    resolvable: nearest_by_mean == *class,
                    nearest_by_mean,
                    similarity,
                });
            }
        }
    }
    Ok(SimilarityReport {
        resolvable: words.iter().filter(|w| w.resolvable).count(),
        total: words.len(),
        words,
    })
}
