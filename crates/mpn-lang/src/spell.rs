//! Typo tolerance: a word that is not in the vocabulary but within a small edit distance of
//! a vocabulary word is read as that word (`pinkk` → `pink`). A real word is never
//! corrected, only unknown ones; ties between candidates at the same distance go to the
//! caller's preferred words in the order of their tiers (e.g. the task's feature words,
//! then its other words), then to the more frequent word.
//!
//! Distance is the optimal-string-alignment edit distance (insertions, deletions,
//! substitutions and adjacent transpositions, each 1; `strsim::osa_distance`): one edit for
//! words of up to [`LONG_WORD`] − 1 letters, two for longer ones.

use std::collections::{HashMap, HashSet};

/// Words of at least this many letters may be two edits away from their correction.
pub const LONG_WORD: usize = 8;
/// Words shorter than this are never corrected (too many real words are one edit away).
pub const MIN_WORD: usize = 3;

/// One correction made while reading a sentence.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Correction {
    /// The word as typed (lowercased).
    pub from: String,
    /// The vocabulary word it was read as.
    pub to: String,
}

/// Finds the vocabulary word an unknown word most likely misspells.
#[derive(Clone, Debug, Default)]
pub struct Corrector {
    /// Vocabulary words by length (characters), each with its frequency rank and
    /// [`letter_mask`].
    by_len: HashMap<usize, Vec<(usize, u64, String)>>,
    known: HashSet<String>,
    /// Preference tier of a word (lower is preferred); words in no tier come last.
    tiers: HashMap<String, usize>,
}

impl Corrector {
    /// A corrector over `vocabulary` (most frequent first: the order is the tie-break of
    /// last resort) that prefers `preferred` words among candidates at the same distance.
    pub fn new<I, P>(vocabulary: I, preferred: P) -> Self
    where
        I: IntoIterator<Item = String>,
        P: IntoIterator<Item = String>,
    {
        Self::with_tiers(vocabulary, [preferred.into_iter().collect::<Vec<_>>()])
    }

    /// A corrector whose preferred words come in tiers: among candidates at the same
    /// distance, a word of an earlier tier wins over one of a later tier, which wins over a
    /// word in none.
    pub fn with_tiers<I, T, P>(vocabulary: I, tiers: T) -> Self
    where
        I: IntoIterator<Item = String>,
        T: IntoIterator<Item = P>,
        P: IntoIterator<Item = String>,
    {
        let mut c = Corrector::default();
        for (rank, w) in vocabulary.into_iter().enumerate() {
            if c.known.insert(w.clone()) && is_word(&w) {
                c.by_len
                    .entry(w.chars().count())
                    .or_default()
                    .push((rank, letter_mask(&w), w));
            }
        }
        for (tier, words) in tiers.into_iter().enumerate() {
            for w in words {
                c.tiers.entry(w).or_insert(tier);
            }
        }
        c
    }

    /// Whether `word` is in the vocabulary.
    pub fn knows(&self, word: &str) -> bool {
        self.known.contains(word)
    }

    /// The correction of `word`, or `None` when it is a vocabulary word, not a plain
    /// lowercase word of at least [`MIN_WORD`] letters, or no vocabulary word is close.
    pub fn correct(&self, word: &str) -> Option<String> {
        if self.known.contains(word) || !is_word(word) {
            return None;
        }
        let len = word.chars().count();
        if len < MIN_WORD {
            return None;
        }
        let max = if len >= LONG_WORD { 2 } else { 1 };
        let mask = letter_mask(word);
        let mut best: Option<(usize, usize, usize, &str)> = None;
        for l in len.saturating_sub(max)..=len + max {
            for (rank, m, cand) in self.by_len.get(&l).into_iter().flatten() {
                // Each edit changes at most two bits of the mask: a cheap exact filter.
                if (mask ^ m).count_ones() as usize > 2 * max {
                    continue;
                }
                let d = strsim::osa_distance(word, cand);
                if d > max {
                    continue;
                }
                let tier = self.tiers.get(cand).copied().unwrap_or(usize::MAX);
                let key = (d, tier, *rank, cand.as_str());
                if best.is_none_or(|b| key < b) {
                    best = Some(key);
                }
            }
        }
        best.map(|(_, _, _, w)| w.to_string())
    }
}

/// The set of a word's letters as bits (letter code mod 64). An insertion or a deletion
/// changes at most one bit, a substitution two, a transposition none; so two words `d`
/// edits apart have masks that differ in at most `2·d` bits.
fn letter_mask(w: &str) -> u64 {
    w.chars().fold(0, |m, c| m | 1 << (c as u32 % 64))
}

/// Lowercase letters only (ASCII or not): numbers, punctuation and mixed tokens are never
/// corrected.
fn is_word(w: &str) -> bool {
    !w.is_empty() && w.chars().all(|c| c.is_alphabetic() && !c.is_uppercase())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corrector() -> Corrector {
        let vocab = [
            "the", "pink", "pin", "blue", "blow", "bile", "square", "sapphire", "red",
        ];
        Corrector::new(
            vocab.iter().map(|s| s.to_string()),
            ["pink", "blue", "square", "sapphire", "red"].map(String::from),
        )
    }

    #[test]
    fn an_earlier_tier_wins_a_tie() {
        let vocab = ["and", "red", "end"].map(String::from);
        let c = Corrector::with_tiers(vocab, [vec!["red".to_string()], vec!["and".to_string()]]);
        assert_eq!(c.correct("rnd").as_deref(), Some("red"));
        let c = Corrector::new(["and", "end"].map(String::from), Vec::<String>::new());
        assert_eq!(
            c.correct("rnd").as_deref(),
            Some("and"),
            "the more frequent word"
        );
    }

    #[test]
    fn typos_round_trip_and_real_words_stay() {
        let c = corrector();
        for (typo, want) in [
            ("pinkk", "pink"),
            ("bleu", "blue"),
            ("blie", "blue"),
            ("sqaure", "square"),
            ("sapphrie", "sapphire"),
            ("saphire", "sapphire"),
        ] {
            assert_eq!(c.correct(typo).as_deref(), Some(want), "{typo}");
        }
        for real in ["pin", "blow", "bile", "the", "red"] {
            assert_eq!(c.correct(real), None, "{real} is a word");
        }
        assert_eq!(c.correct("xq"), None, "too short");
        assert_eq!(c.correct("zzzzzz"), None, "nothing close");
        assert_eq!(c.correct("p1nk"), None, "not a plain word");
    }

    /// `a` after `edits` (kind, position, letter): insert, delete, substitute, transpose.
    fn edited(a: &str, edits: &[(u8, usize, char)]) -> String {
        let mut w: Vec<char> = a.chars().collect();
        for &(kind, at, c) in edits {
            let n = w.len();
            match kind {
                0 => w.insert(at % (n + 1), c),
                1 if n > 0 => drop(w.remove(at % n)),
                2 if n > 0 => w[at % n] = c,
                3 if n > 1 => w.swap(at % (n - 1), at % (n - 1) + 1),
                _ => {}
            }
        }
        w.into_iter().collect()
    }

    proptest::proptest! {
        /// The mask filter is exact: it never skips a word within the edit budget.
        #[test]
        fn letter_masks_bound_the_edit_distance(
            a in "[a-eé]{0,10}",
            edits in proptest::collection::vec((0u8..4, 0usize..64, proptest::char::range('a', 'f')), 0..4),
        ) {
            let b = edited(&a, &edits);
            let d = strsim::osa_distance(&a, &b);
            let bits = (letter_mask(&a) ^ letter_mask(&b)).count_ones() as usize;
            proptest::prop_assert!(bits <= 2 * d, "{a} / {b}: {bits} bits, {d} edits");
        }
    }
}
