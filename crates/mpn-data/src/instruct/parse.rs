//! Reading a command back: which of its words speak about a bowl. Adjectives directly in
//! front of the carried object's noun (`the red cube`, `the little dark block`) describe
//! the object, not the target, so they are not bowl features.

use mpn_sim::{Color, Shape, Size};

use super::words::{color_words, shape_words, size_words, COLOR_MODIFIERS, OBJECTS};

/// Whether `w` is a word of the generator's colour, size or shape lexicons.
pub(crate) fn is_feature_word(w: &str) -> bool {
    Color::ALL
        .iter()
        .any(|&c| color_words(c).words().any(|x| x == w))
        || Size::ALL
            .iter()
            .any(|&s| size_words(s).words().any(|x| x == w))
        || Shape::ALL
            .iter()
            .any(|&s| shape_words(s).words().any(|x| x == w))
}

/// Whether `w` is a feature word or a colour modifier (`dark`).
fn is_adjective(w: &str) -> bool {
    is_feature_word(w) || COLOR_MODIFIERS.words().any(|x| x == w)
}

/// For each word of `words`, whether it describes the carried object: an object noun of
/// [`OBJECTS`] and the run of adjectives right before it. `extra_adjective` widens what
/// counts as an adjective (e.g. words of a grounded lexicon the generator does not use).
pub fn object_words(words: &[&str], extra_adjective: impl Fn(&str) -> bool) -> Vec<bool> {
    let mut out = vec![false; words.len()];
    for (i, w) in words.iter().enumerate() {
        if !OBJECTS.words().any(|x| x == *w) {
            continue;
        }
        out[i] = true;
        let mut j = i;
        while j > 0 && (is_adjective(words[j - 1]) || extra_adjective(words[j - 1])) {
            j -= 1;
            out[j] = true;
        }
    }
    out
}

/// The words of `sentence` (split on whitespace) that may speak about a bowl: all but
/// those that describe the carried object ([`object_words`]).
pub fn bowl_words(sentence: &str) -> Vec<&str> {
    let words: Vec<&str> = sentence.split_whitespace().collect();
    let object = object_words(&words, |_| false);
    words
        .into_iter()
        .zip(object)
        .filter(|(_, o)| !o)
        .map(|(w, _)| w)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adjectives_of_the_object_are_not_bowl_words() {
        assert_eq!(
            bowl_words("drop the little dark red cube into the blue bowl"),
            ["drop", "the", "into", "the", "blue", "bowl"]
        );
        assert_eq!(
            bowl_words("put it in the big one"),
            ["put", "it", "in", "the", "big", "one"]
        );
    }
}
