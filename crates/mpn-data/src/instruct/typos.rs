//! Misspellings for the `typos` evaluation condition: one random character edit of a word
//! (insertion, deletion, substitution or adjacent transposition) that is not itself a word
//! of the shipped vocabulary (the GloVe subset and the grounded lexicon's extra words), so
//! reading it right takes typo tolerance, not luck.

use std::collections::HashSet;
use std::sync::OnceLock;

use rand::Rng;

const GLOVE_VOCAB: &str = include_str!("../../../../assets/glove/vocab.txt");

/// Most edits tried before giving up on a word whose every neighbour is a word.
pub const MAX_TYPO_TRIES: usize = 256;

/// Every word of the shipped vocabulary: the GloVe subset's and the grounded lexicon's.
pub fn known_words() -> &'static HashSet<&'static str> {
    static WORDS: OnceLock<HashSet<&'static str>> = OnceLock::new();
    WORDS.get_or_init(|| {
        let mut w: HashSet<&'static str> = GLOVE_VOCAB.lines().filter(|l| !l.is_empty()).collect();
        w.extend(mpn_lexicon::GroundedLexicon::shipped().words());
        w
    })
}

/// `word` with one random edit that is not a known word, or `None` after
/// [`MAX_TYPO_TRIES`] tries (every neighbour tried was a word).
pub fn misspell<R: Rng + ?Sized>(word: &str, rng: &mut R) -> Option<String> {
    let chars: Vec<char> = word.chars().collect();
    let letter = |rng: &mut R| (b'a' + rng.random_range(0..26u8)) as char;
    for _ in 0..MAX_TYPO_TRIES {
        let mut c = chars.clone();
        match rng.random_range(0..4u8) {
            0 => {
                let at = rng.random_range(0..=c.len());
                c.insert(at, letter(rng));
            }
            1 if c.len() > 1 => {
                c.remove(rng.random_range(0..c.len()));
            }
            2 if !c.is_empty() => {
                let at = rng.random_range(0..c.len());
                c[at] = letter(rng);
            }
            3 if c.len() > 1 => {
                let at = rng.random_range(0..c.len() - 1);
                c.swap(at, at + 1);
            }
            _ => continue,
        }
        let typo: String = c.into_iter().collect();
        if typo != word && !known_words().contains(typo.as_str()) {
            return Some(typo);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn misspellings_are_one_edit_away_and_not_words() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for w in ["red", "pink", "sapphire", "large", "round", "quadrilateral"] {
            for _ in 0..50 {
                let t = misspell(w, &mut rng).unwrap();
                assert!(!known_words().contains(t.as_str()), "{t} is a word");
                assert_eq!(strsim::osa_distance(w, &t), 1, "{w} → {t}");
            }
        }
        assert!(known_words().contains("bowl") && known_words().contains("the"));
    }
}
