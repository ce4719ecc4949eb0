//! Comparative and superlative forms of the size words, read from the grounded lexicon
//! (`assets/lexicon/grounded.tsv`, built from WordNet's exception lists and regular -er/-est
//! morphology; see `assets/README.md`), so the generator's degree forms come from the
//! lexicon rather than a hand list. Embedded at compile time: nothing is read at run time.

/// The lexicon's rows for words in the GloVe subset.
const GROUNDED_TSV: &str = include_str!("../../../../assets/lexicon/grounded.tsv");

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

/// Every comparative and superlative the lexicon lists, in its (alphabetical) row order.
pub(crate) fn degree_forms() -> Vec<DegreeForm> {
    let mut out = Vec::new();
    let mut columns: Option<(usize, usize, usize)> = None;
    for line in GROUNDED_TSV.lines() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&'static str> = line.split('\t').collect();
        let Some((word, degree, base)) = columns else {
            let find = |name: &str| cells.iter().position(|c| *c == name);
            columns = find("word")
                .zip(find("degree"))
                .zip(find("base"))
                .map(|((w, d), b)| (w, d, b));
            continue;
        };
        let (Some(&w), Some(&d), Some(&b)) = (cells.get(word), cells.get(degree), cells.get(base))
        else {
            continue;
        };
        match d {
            "comparative" => out.push(DegreeForm {
                word: w,
                base: b,
                superlative: false,
            }),
            "superlative" => out.push(DegreeForm {
                word: w,
                base: b,
                superlative: true,
            }),
            _ => {}
        }
    }
    out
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
