//! Reading a typed command the way a person would check it: which bowl features its words
//! name, where each reading comes from, which words describe the carried object instead,
//! and which words sit where a bowl feature would but mean nothing known.
//!
//! A word names a feature when it is one of the instruction generator's synonyms (the
//! words the policy was trained on) or when the grounded lexicon knows it
//! ([`mpn_lexicon::GroundedLexicon::shipped`]): a size polarity, a shape class, or a survey
//! colour, read as the nearest bowl colour in CIEDE2000 at equal lightness (hue and chroma,
//! as the presets' word vectors compare them: [`ColourMetric::Chromatic`]; both of the two
//! nearest when the second is less than [`AMBIGUOUS_COLOR_RATIO`] times as far: `violet` is
//! between pink and blue; none for a colour without hue, chroma below [`NEUTRAL_CHROMA`]:
//! no bowl is white, grey or black). Adjectives right before the carried object's noun (`the red cube`) describe the
//! object, not a bowl ([`mpn_data::instruct::object_words`]).

use mpn_data::instruct::{color_words, object_words, shape_words, size_words, NOUNS};
use mpn_lexicon::{chroma, srgb_to_lab, ColourMetric, GroundedLexicon, ShapeClass};
use mpn_sim::{BowlKind, Color, Condition, Scene, Shape, Size};
use serde::{Deserialize, Serialize};

/// A second-nearest bowl colour within this factor of the nearest one's distance makes a
/// colour word ambiguous between the two.
pub const AMBIGUOUS_COLOR_RATIO: f32 = 1.25;

/// A lexicon colour whose CIELAB chroma `C*` is below this has no hue to speak of (white,
/// greys, black, silver, linen): it names no bowl colour, all five being saturated hues.
pub const NEUTRAL_CHROMA: f32 = 10.0;

/// Where a word's reading comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReadingSource {
    /// One of the instruction generator's synonyms.
    Generator,
    /// The grounded lexicon (XKCD colour survey, WordNet).
    Lexicon,
}

/// What one word of a command says about the target bowl.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WordReading {
    /// The word.
    pub word: String,
    /// The feature it names.
    pub feature: Condition,
    /// The values it may mean (one, or two for a colour between two bowl colours):
    /// `large`, `round`, `pink`, …; none for a colour no bowl has (`NEUTRAL_CHROMA`).
    pub values: Vec<String>,
    /// Where the reading comes from.
    pub source: ReadingSource,
    /// Whether a negation governs it (`not round`, `isn't red`, `non-square`): the target
    /// is then a bowl *without* these values (`NEGATIONS`).
    #[serde(default)]
    pub negated: bool,
}

/// Words that negate a feature word one or two words after them (`not`, `non` of
/// `non-square`, `t` of `isn't` once punctuation is split off; not `no`, which is as often
/// an interjection: "no, the red one"). The instruction generator never negates, so the
/// policy was not trained to read them.
pub const NEGATIONS: [&str; 3] = ["not", "non", "t"];

/// The bowl features and container nouns a command's words name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NamedTarget {
    /// Sizes named.
    pub sizes: Vec<Size>,
    /// Shapes named.
    pub shapes: Vec<Shape>,
    /// Colours named.
    pub colors: Vec<Color>,
    /// Container nouns used (`bowl`, `basin`, …).
    pub nouns: Vec<String>,
    /// Each feature word and how it was read.
    #[serde(default)]
    pub words: Vec<WordReading>,
    /// Words that describe the carried object (`red` in `the red cube`), not a bowl.
    #[serde(default)]
    pub object_words: Vec<String>,
    /// Colour words without hue (`white`, `grey`; `NEUTRAL_CHROMA`): no bowl fits them.
    #[serde(default)]
    pub neutral_colours: Vec<String>,
}

impl NamedTarget {
    /// Whether the words name any bowl at all (a feature or a container noun).
    pub fn names_bowl(&self) -> bool {
        !(self.sizes.is_empty()
            && self.shapes.is_empty()
            && self.colors.is_empty()
            && self.nouns.is_empty()
            && self.neutral_colours.is_empty())
    }

    /// Whether `kind` fits every named feature (a feature with several named values fits
    /// any of them) and has none of the negated ones; no kind fits a colour without hue.
    pub fn fits(&self, kind: BowlKind) -> bool {
        self.neutral_colours.is_empty()
            && !self.words.iter().any(|r| {
                r.negated
                    && r.values.iter().any(|v| match r.feature {
                        Condition::Size => kind.size.name() == v,
                        Condition::Shape => kind.shape.name() == v,
                        Condition::Color => kind.color.name() == v,
                    })
            })
            && (self.sizes.is_empty() || self.sizes.contains(&kind.size))
            && (self.shapes.is_empty() || self.shapes.contains(&kind.shape))
            && (self.colors.is_empty() || self.colors.contains(&kind.color))
    }

    /// Indices of the bowls of `scene` that fit.
    pub fn matching(&self, scene: &Scene) -> Vec<usize> {
        (0..scene.bowls.len())
            .filter(|&i| self.fits(scene.bowls[i].kind))
            .collect()
    }
}

fn push_unique<T: PartialEq>(v: &mut Vec<T>, x: T) {
    if !v.contains(&x) {
        v.push(x);
    }
}

/// The bowl colours nearest to a CIELAB colour: the nearest, and the second when it is
/// almost as near ([`AMBIGUOUS_COLOR_RATIO`]).
pub fn nearest_bowl_colors(lab: [f32; 3]) -> Vec<Color> {
    let mut d: Vec<(f32, Color)> = Color::ALL
        .iter()
        .map(|&c| {
            (
                ColourMetric::Chromatic.delta_e(lab, srgb_to_lab(c.rgb())),
                c,
            )
        })
        .collect();
    d.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = vec![d[0].1];
    if d[1].0 <= d[0].0 * AMBIGUOUS_COLOR_RATIO {
        out.push(d[1].1);
    }
    out
}

/// How `w` reads as a bowl feature, if it names one.
fn read_word(w: &str) -> Option<(Condition, Vec<&'static str>, ReadingSource)> {
    use ReadingSource::{Generator, Lexicon};
    for s in Size::ALL {
        if size_words(s).words().any(|x| x == w) {
            return Some((Condition::Size, vec![s.name()], Generator));
        }
    }
    for s in Shape::ALL {
        if shape_words(s).words().any(|x| x == w) {
            return Some((Condition::Shape, vec![s.name()], Generator));
        }
    }
    for c in Color::ALL {
        if color_words(c).words().any(|x| x == w) {
            return Some((Condition::Color, vec![c.name()], Generator));
        }
    }
    let e = GroundedLexicon::shipped().get(w)?;
    if let Some(s) = e.size {
        let size = if s > 0.0 { Size::Large } else { Size::Small };
        return Some((Condition::Size, vec![size.name()], Lexicon));
    }
    if let Some(s) = e.shape {
        let shape = match s {
            ShapeClass::Round => Shape::Round,
            ShapeClass::Square => Shape::Square,
        };
        return Some((Condition::Shape, vec![shape.name()], Lexicon));
    }
    let lab = e.lab?;
    if chroma(lab) < NEUTRAL_CHROMA {
        return Some((Condition::Color, Vec::new(), Lexicon));
    }
    let colors = nearest_bowl_colors(lab).iter().map(|c| c.name()).collect();
    Some((Condition::Color, colors, Lexicon))
}

/// What the words of a normalized sentence name.
pub fn parse_target(sentence: &str) -> NamedTarget {
    let mut t = NamedTarget::default();
    let words: Vec<&str> = sentence.split_whitespace().collect();
    let object = object_words(&words, |w| read_word(w).is_some());
    for (i, (w, is_object)) in words.iter().zip(object).enumerate() {
        if is_object {
            if read_word(w).is_some() {
                t.object_words.push(w.to_string());
            }
            continue;
        }
        if NOUNS.words().any(|x| x == *w) {
            push_unique(&mut t.nouns, w.to_string());
            continue;
        }
        let Some((feature, values, source)) = read_word(w) else {
            continue;
        };
        let negated = negated_at(&words, i);
        if values.is_empty() && !negated {
            push_unique(&mut t.neutral_colours, w.to_string());
        }
        for v in values.iter().filter(|_| !negated) {
            match feature {
                Condition::Size => Size::ALL
                    .into_iter()
                    .filter(|s| s.name() == *v)
                    .for_each(|s| push_unique(&mut t.sizes, s)),
                Condition::Shape => Shape::ALL
                    .into_iter()
                    .filter(|s| s.name() == *v)
                    .for_each(|s| push_unique(&mut t.shapes, s)),
                Condition::Color => Color::ALL
                    .into_iter()
                    .filter(|c| c.name() == *v)
                    .for_each(|c| push_unique(&mut t.colors, c)),
            }
        }
        t.words.push(WordReading {
            word: w.to_string(),
            feature,
            values: values.iter().map(|v| v.to_string()).collect(),
            source,
            negated,
        });
    }
    t
}

/// Whether a negation stands one or two words before `words[i]` with no feature word or
/// container noun in between (`not round`, `not the red`, `isn't a large`).
fn negated_at(words: &[&str], i: usize) -> bool {
    (1..=2).take_while(|&k| k <= i).any(|k| {
        NEGATIONS.contains(&words[i - k])
            && words[i - k + 1..i]
                .iter()
                .all(|w| read_word(w).is_none() && !NOUNS.words().any(|x| x == *w))
    })
}

/// An unknown word where a bowl feature would be, with the feature words it is nearest to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnknownFeatureWord {
    /// The word.
    pub word: String,
    /// Known feature words within a few edits (nearest first), maybe what was meant.
    pub near: Vec<String>,
}

/// Words of `sentence` that are in `unknown` (the policy's unknown words) and stand right
/// before a container noun or after `is`/`and` (where the generator puts bowl features),
/// each with up to three known feature words at most two edits away.
pub fn unknown_feature_words(sentence: &str, unknown: &[String]) -> Vec<UnknownFeatureWord> {
    let words: Vec<&str> = sentence.split_whitespace().collect();
    let mut out = Vec::new();
    for (i, w) in words.iter().enumerate() {
        if !unknown.iter().any(|u| u.to_lowercase() == *w) {
            continue;
        }
        let before_noun = words
            .get(i + 1)
            .is_some_and(|n| NOUNS.words().any(|x| x == *n) || read_word(n).is_some());
        let after_copula = i > 0 && matches!(words[i - 1], "is" | "and");
        if before_noun || after_copula {
            out.push(UnknownFeatureWord {
                word: w.to_string(),
                near: near_feature_words(w),
            });
        }
    }
    out
}

/// Up to three feature words (generator synonyms first, then lexicon words) at most two
/// edits from `w`, nearest first.
pub fn near_feature_words(w: &str) -> Vec<String> {
    let mut cands: Vec<(usize, bool, String)> = Vec::new();
    let mut consider = |x: &str, generator: bool| {
        let d = strsim::osa_distance(w, x);
        if d <= 2 && x != w {
            cands.push((d, !generator, x.to_string()));
        }
    };
    for c in Color::ALL {
        color_words(c).words().for_each(|x| consider(x, true));
    }
    for s in Size::ALL {
        size_words(s).words().for_each(|x| consider(x, true));
    }
    for s in Shape::ALL {
        shape_words(s).words().for_each(|x| consider(x, true));
    }
    GroundedLexicon::shipped()
        .words()
        .for_each(|x| consider(x, false));
    cands.sort();
    cands.dedup_by(|a, b| a.2 == b.2);
    cands.into_iter().take(3).map(|c| c.2).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parsing() {
        let t = parse_target("drop the brick into the scarlet vessel");
        assert_eq!(t.colors, vec![Color::Red]);
        assert_eq!(t.nouns, vec!["vessel".to_string()]);
        assert!(t.names_bowl());
        assert!(!parse_target("hello there").names_bowl());
        let t = parse_target("the big round or square bowl");
        assert_eq!(t.sizes, vec![Size::Large]);
        assert_eq!(t.shapes.len(), 2);
    }

    #[test]
    fn lexicon_words_and_object_adjectives() {
        let t = parse_target("put the little red cube into the enormous navy bowl");
        assert_eq!(t.sizes, vec![Size::Large], "little describes the cube");
        assert_eq!(t.colors, vec![Color::Blue], "red describes the cube");
        assert_eq!(t.object_words, ["little", "red"]);
        let enormous = t.words.iter().find(|r| r.word == "enormous").unwrap();
        assert_eq!(enormous.source, ReadingSource::Lexicon);
        let t = parse_target("the biggest one");
        assert_eq!(t.sizes, vec![Size::Large]);
    }

    #[test]
    fn lexicon_colours_read_by_hue() {
        // Dark shades keep their hue's bowl; violet is between the blue and pink bowls.
        assert_eq!(parse_target("the rust bowl").colors, vec![Color::Red]);
        assert_eq!(
            parse_target("the ultramarine bowl").colors,
            vec![Color::Blue]
        );
        let mut violet = parse_target("the violet bowl").colors;
        violet.sort_by_key(|c| c.index());
        assert_eq!(violet, vec![Color::Blue, Color::Pink]);
        assert_eq!(
            nearest_bowl_colors(srgb_to_lab([194, 0, 120])),
            vec![Color::Pink]
        );
    }

    #[test]
    fn negated_features_exclude_their_values() {
        let kind = |size, shape, color| BowlKind { size, shape, color };
        let t = parse_target("put it in the bowl that is not round");
        assert!(t.words[0].negated && t.shapes.is_empty(), "{t:?}");
        assert!(t.fits(kind(Size::Small, Shape::Square, Color::Red)));
        assert!(!t.fits(kind(Size::Small, Shape::Round, Color::Red)));
        // "isn't" and "non-" arrive split by normalization; a positive word still counts.
        let t = parse_target("the blue bowl that isn t large");
        assert_eq!(t.colors, vec![Color::Blue]);
        assert!(t.fits(kind(Size::Small, Shape::Round, Color::Blue)));
        assert!(!t.fits(kind(Size::Large, Shape::Round, Color::Blue)));
        assert!(!t.fits(kind(Size::Small, Shape::Round, Color::Red)));
        assert!(parse_target("the non square dish").words[0].negated);
        // A negation reaches over an article, not over another feature word or a noun.
        let t = parse_target("not the red bowl but the green one");
        let negated: Vec<bool> = t.words.iter().map(|r| r.negated).collect();
        assert_eq!(negated, vec![true, false]);
        assert!(!parse_target("no the red one").words[0].negated);
        assert!(!parse_target("the red bowl").words[0].negated);
    }

    #[test]
    fn colours_without_hue_name_no_bowl() {
        for w in ["white", "grey", "gray", "black", "silver", "charcoal"] {
            let t = parse_target(&format!("put it in the {w} bowl"));
            assert_eq!(t.neutral_colours, vec![w.to_string()], "{w}");
            assert!(t.colors.is_empty() && t.names_bowl(), "{w}");
            assert!(t.words[0].values.is_empty(), "{w}");
            assert!(BowlKind::ALL.iter().all(|k| !t.fits(*k)), "{w}");
        }
        // Every bowl colour itself is a hue, and a greyish blue still reads as blue.
        for c in Color::ALL {
            assert!(chroma(srgb_to_lab(c.rgb())) > 2.0 * NEUTRAL_CHROMA, "{c:?}");
        }
        assert_eq!(parse_target("the slate bowl").colors, vec![Color::Blue]);
        assert!(parse_target("the large bowl").neutral_colours.is_empty());
    }

    #[test]
    fn unknown_words_in_feature_slots_get_near_matches() {
        let u = unknown_feature_words("put it in the purpel bowl", &["purpel".into()]);
        assert_eq!(u.len(), 1);
        assert!(u[0].near.contains(&"purple".to_string()), "{:?}", u[0].near);
        assert!(unknown_feature_words("put it in the bowl xyzzy", &["xyzzy".into()]).is_empty());
    }
}
