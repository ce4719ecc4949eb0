//! The task-specific instruction generator: English commands that name the target bowl of
//! a binning scene ("drop the cube into the large crimson bowl", "move towards the round
//! basin", …).
//!
//! A sentence is a [template](TEMPLATES) whose slots are filled from synonym
//! [lexicons](Lexicon) — verbs by family, the carried object, the container noun — and a
//! *target phrase* built from the container noun and adjectives for the named bowl
//! features (size, shape, colour), either before the noun in one of two orders
//! (`large round red bowl`, `large red round bowl`) or after it (`bowl that is large round
//! and red`).
//!
//! **Which features are named.** Without a condition, the target is named with a *minimal*
//! set of features that tells it apart from every other bowl in the scene (no smaller set
//! does); when several sets of that size work, one is drawn at random
//! ([`minimal_feature_sets`]). Under a feature condition only that feature is named.
//!
//! **Held-out split.** Every lexicon and the template list are split into words and
//! templates that training uses ([`Split::Train`]) and a fixed held-out part kept for
//! evaluation ([`Split::HeldOut`]): the held-out words are `scarlet`, `emerald`,
//! `sapphire`, `amber`, `magenta` (one per colour), `huge`, `miniature`, `circular`,
//! `quadrilateral`, the noun `vessel`, the object `brick`, the verbs `proceed`, `unload`,
//! `insert`, `transport`, plus six held-out templates. A train sentence uses only train
//! words and templates; a held-out sentence uses at least one held-out word or template
//! (the rest is drawn from both parts).
//!
//! Everything is lowercase ASCII words separated by single spaces, no punctuation, and
//! every word is in the GloVe subset shipped in `assets/glove` (see [`vocabulary`]).
//! All randomness comes from the caller's rng, so a seeded `ChaCha8Rng` gives the same
//! sentences on every platform. Changing any list or template changes the generated data:
//! bump [`INSTRUCT_VERSION`].

use std::collections::BTreeSet;

use mpn_sim::{BowlKind, Condition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{DataError, Result};

mod features;
mod morphology;
mod parse;
mod typos;
mod words;

pub use features::{minimal_feature_sets, Features};
pub use parse::{bowl_words, object_words};
pub use typos::{known_words, misspell, MAX_TYPO_TRIES};
use words::{all_lexicons, slot_lexicon, PHRASE_WORDS};
pub use words::{
    color_words, object_adjectives, shape_words, size_words, Lexicon, Template, CARRY_VERBS,
    COLOR_MODIFIERS, DROP_VERBS, MOVE_VERBS, NOUNS, OBJECTS, PREFIXES, PUT_VERBS, SUFFIXES,
    TEMPLATES,
};

/// Most words a generated command has (the longest template, every decoration and all
/// three features in the post-nominal form); a model's `sentence_len` must be at least this.
pub const MAX_COMMAND_WORDS: usize = 24;

/// Version of the word lists, templates and sampling rules; recorded in dataset manifests.
pub const INSTRUCT_VERSION: u32 = 2;

/// Which part of the vocabulary and templates a sentence may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Only the training words and templates.
    Train,
    /// At least one held-out word or template (the rest from both parts).
    HeldOut,
}

/// A generated command.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Instruction {
    /// The sentence: lowercase words separated by single spaces.
    pub text: String,
    /// The bowl features the sentence names.
    pub features: Features,
    /// Index into [`TEMPLATES`] of the template used.
    pub template: usize,
}

/// A command for the scene with bowl kinds `kinds` whose target is `kinds[target]`.
///
/// With `condition = None` the target is named by a minimal identifying feature set, ties
/// broken with `rng` ([`minimal_feature_sets`]); with `Some(f)` only the feature `f` is
/// named. Errors: `target` out of range; a condition whose feature alone does not tell the
/// target apart; a scene where no feature set does (duplicate kinds).
pub fn describe<R: Rng + ?Sized>(
    kinds: &[BowlKind],
    target: usize,
    condition: Option<Condition>,
    split: Split,
    rng: &mut R,
) -> Result<Instruction> {
    if target >= kinds.len() {
        return Err(DataError::InvalidArgument {
            what: "target",
            message: format!("index {target} but the scene has {} bowls", kinds.len()),
        });
    }
    let features = match condition {
        Some(c) => {
            let f = Features::only(c);
            if !f.identifies(kinds, target) {
                return Err(DataError::InvalidArgument {
                    what: "condition",
                    message: format!(
                        "the {} of the target ({}) is shared by another bowl of the scene",
                        c.name(),
                        kinds[target]
                    ),
                });
            }
            f
        }
        None => {
            let sets = minimal_feature_sets(kinds, target);
            if sets.is_empty() {
                return Err(DataError::InvalidArgument {
                    what: "kinds",
                    message: format!(
                        "another bowl has the same kind as the target ({}); no description identifies it",
                        kinds[target]
                    ),
                });
            }
            sets[rng.random_range(0..sets.len())]
        }
    };
    Ok(describe_kind(kinds[target], features, split, rng))
}

/// A command naming a bowl kind `absent` that is not in the scene (for uncertainty tests):
/// the named features are a minimal set on which no bowl of `kinds` agrees with `absent`
/// (ties broken with `rng`), so the command matches no bowl on the table. Error when
/// `absent` is one of `kinds`.
pub fn describe_absent<R: Rng + ?Sized>(
    kinds: &[BowlKind],
    absent: BowlKind,
    split: Split,
    rng: &mut R,
) -> Result<Instruction> {
    if kinds.contains(&absent) {
        return Err(DataError::InvalidArgument {
            what: "absent",
            message: format!("{absent} is present in the scene"),
        });
    }
    let sets: Vec<Features> = (0..=3)
        .map(|k| {
            Features::subsets()
                .into_iter()
                .filter(|f| f.len() == k && kinds.iter().all(|b| !f.agree(*b, absent)))
                .collect::<Vec<_>>()
        })
        .find(|s| !s.is_empty())
        .unwrap_or_else(|| vec![Features::ALL]);
    let features = sets[rng.random_range(0..sets.len())];
    Ok(describe_kind(absent, features, split, rng))
}

/// The invalid command of a training episode (outlier exposure): a bowl kind absent from
/// the scene, uniformly among the absent kinds, named by the minimal features no bowl of
/// the scene shares ([`describe_absent`]), in the training vocabulary. A function of the
/// scene seed alone (stream [`crate::seeds::STREAM_TRAIN_INVALID`]), so the same dataset
/// always gives the same commands.
pub fn training_invalid_command(kinds: &[BowlKind], scene_seed: u64) -> Result<String> {
    let mut rng = ChaCha8Rng::seed_from_u64(scene_seed);
    rng.set_stream(crate::seeds::STREAM_TRAIN_INVALID);
    let absent: Vec<BowlKind> = BowlKind::ALL
        .into_iter()
        .filter(|k| !kinds.contains(k))
        .collect();
    let kind = absent
        .get(rng.random_range(0..absent.len().max(1)))
        .copied()
        .ok_or_else(|| DataError::InvalidArgument {
            what: "scene",
            message: "every bowl kind is in the scene: no invalid command exists".into(),
        })?;
    Ok(describe_absent(kinds, kind, Split::Train, &mut rng)?.text)
}

/// How much of everyday phrasing a command carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Style {
    /// Template, slot words and target phrase only (what [`for_each_sentence`] lists).
    Plain,
    /// Plus, each with its own probability, the decorations people add: a polite or
    /// filler prefix and suffix ([`PREFIXES`], [`SUFFIXES`]; imperative templates only), a
    /// colour modifier ([`COLOR_MODIFIERS`]: `dark blue`) and an adjective on the carried
    /// object ([`object_adjectives`]: `the red cube`, never a feature of the target).
    People,
}

/// Probability of a prefix on an imperative template ([`Style::People`]).
pub const P_PREFIX: f64 = 0.3;
/// Probability of a suffix on an imperative template.
pub const P_SUFFIX: f64 = 0.15;
/// Probability of a modifier before a named colour.
pub const P_COLOR_MODIFIER: f64 = 0.2;
/// Probability of an adjective on the carried object (templates with `{obj}`).
pub const P_OBJECT_ADJECTIVE: f64 = 0.2;

/// Which decorations a sentence plan carries.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Decor {
    prefix: bool,
    suffix: bool,
    color_modifier: bool,
    object_adjective: bool,
}

impl Decor {
    fn draw<R: Rng + ?Sized>(style: Style, template: &Template, rng: &mut R) -> Decor {
        if style == Style::Plain {
            return Decor::default();
        }
        let imperative = template.text.starts_with("{move}")
            || template.text.starts_with("{drop}")
            || template.text.starts_with("{put}")
            || template.text.starts_with("{carry}");
        let prefix = rng.random_bool(P_PREFIX) && imperative;
        let suffix = rng.random_bool(P_SUFFIX) && imperative && !prefix;
        let color_modifier = rng.random_bool(P_COLOR_MODIFIER);
        let object_adjective = rng.random_bool(P_OBJECT_ADJECTIVE);
        Decor {
            prefix,
            suffix,
            color_modifier,
            object_adjective,
        }
    }
}

/// A command naming exactly `features` of `kind` (the low-level generator behind
/// [`describe`]): a template and words drawn uniformly with `rng` from `split`'s part, in
/// [`Style::People`].
pub fn describe_kind<R: Rng + ?Sized>(
    kind: BowlKind,
    features: Features,
    split: Split,
    rng: &mut R,
) -> Instruction {
    describe_kind_styled(kind, features, split, Style::People, rng)
}

/// [`describe_kind`] in the given [`Style`].
pub fn describe_kind_styled<R: Rng + ?Sized>(
    kind: BowlKind,
    features: Features,
    split: Split,
    style: Style,
    rng: &mut R,
) -> Instruction {
    let templates: Vec<usize> = (0..TEMPLATES.len())
        .filter(|&i| split == Split::HeldOut || !TEMPLATES[i].held_out)
        .collect();
    let template = templates[rng.random_range(0..templates.len())];
    let forms = Form::for_features(features);
    let form = forms[rng.random_range(0..forms.len())];
    let decor = Decor::draw(style, &TEMPLATES[template], rng);
    let plan = plan(template, kind, features, form, decor);
    let choices: Vec<Lexicon> = plan.iter().filter_map(Piece::lexicon).collect();
    let mut picks: Vec<usize> = match split {
        Split::Train => choices
            .iter()
            .map(|l| rng.random_range(0..l.train.len()))
            .collect(),
        Split::HeldOut => choices
            .iter()
            .map(|l| rng.random_range(0..l.len()))
            .collect(),
    };
    if split == Split::HeldOut && !TEMPLATES[template].held_out {
        // Force one slot that has held-out words to a held-out word (the noun always
        // has one, so there is always a candidate).
        let slots: Vec<usize> = (0..choices.len())
            .filter(|&i| !choices[i].held_out.is_empty())
            .collect();
        if !slots.is_empty() {
            let s = slots[rng.random_range(0..slots.len())];
            let l = choices[s];
            picks[s] = l.train.len() + rng.random_range(0..l.held_out.len());
        }
    }
    let mut text = String::new();
    render(&plan, &picks, &mut text);
    Instruction {
        text,
        features,
        template,
    }
}

/// Calls `f` once for every sentence [`describe_kind_styled`]`(kind, features, split,
/// Style::Plain, _)` can produce (every template, word and phrase form of the split; for
/// [`Split::HeldOut`] only the combinations that use a held-out word or template). A
/// string may be produced more than once (e.g. both adjective orders coincide when only
/// two features are named and one of them is the colour).
pub fn for_each_sentence(
    kind: BowlKind,
    features: Features,
    split: Split,
    mut f: impl FnMut(&str),
) {
    let mut text = String::new();
    for (template, tpl) in TEMPLATES.iter().enumerate() {
        if split == Split::Train && tpl.held_out {
            continue;
        }
        for &form in Form::for_features(features) {
            let plan = plan(template, kind, features, form, Decor::default());
            let choices: Vec<Lexicon> = plan.iter().filter_map(Piece::lexicon).collect();
            let limits: Vec<usize> = choices
                .iter()
                .map(|l| match split {
                    Split::Train => l.train.len(),
                    Split::HeldOut => l.len(),
                })
                .collect();
            let mut picks = vec![0usize; limits.len()];
            loop {
                let held =
                    tpl.held_out || picks.iter().zip(&choices).any(|(&p, l)| l.is_held_out(p));
                if split == Split::Train || held {
                    text.clear();
                    render(&plan, &picks, &mut text);
                    f(&text);
                }
                // Odometer over the picks.
                let mut i = 0;
                while i < picks.len() {
                    picks[i] += 1;
                    if picks[i] < limits[i] {
                        break;
                    }
                    picks[i] = 0;
                    i += 1;
                }
                if i == picks.len() {
                    break;
                }
            }
        }
    }
}

/// Every word the generator can produce, held-out ones included (what the GloVe subset
/// must contain).
pub fn vocabulary() -> BTreeSet<String> {
    let mut words = BTreeSet::new();
    for tpl in &TEMPLATES {
        for tok in tpl.text.split(' ') {
            if !tok.starts_with('{') {
                words.insert(tok.to_string());
            }
        }
    }
    for w in PHRASE_WORDS {
        words.insert(w.to_string());
    }
    for l in all_lexicons() {
        words.extend(l.words().flat_map(|w| w.split(' ')).map(str::to_string));
    }
    words
}

/// The held-out words: every word of a lexicon's held-out entries that no training entry
/// uses (a held-out entry such as `would you kindly` is recognised by `kindly`).
pub fn held_out_words() -> BTreeSet<String> {
    let lexicons = all_lexicons();
    let train: BTreeSet<&str> = lexicons
        .iter()
        .flat_map(|l| l.train.iter().flat_map(|w| w.split(' ')))
        .collect();
    lexicons
        .iter()
        .flat_map(|l| l.held_out.iter().flat_map(|w| w.split(' ')))
        .filter(|w| !train.contains(w))
        .map(str::to_string)
        .collect()
}

/// How the target phrase places its adjectives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Form {
    /// Size, shape, colour, noun: `large round red bowl`.
    PreSizeShapeColor,
    /// Size, colour, shape, noun: `large red round bowl`.
    PreSizeColorShape,
    /// Noun, `that is`, adjectives (size, shape, `and` colour): `bowl that is large and red`.
    Post,
}

impl Form {
    fn for_features(f: Features) -> &'static [Form] {
        match f.len() {
            0 => &[Form::PreSizeShapeColor],
            1 => &[Form::PreSizeShapeColor, Form::Post],
            _ => &[Form::PreSizeShapeColor, Form::PreSizeColorShape, Form::Post],
        }
    }
}

/// One word position of a sentence plan.
#[derive(Clone, Copy, Debug)]
enum Piece {
    Lit(&'static str),
    Choice(Lexicon),
}

impl Piece {
    fn lexicon(&self) -> Option<Lexicon> {
        match self {
            Piece::Lit(_) => None,
            Piece::Choice(l) => Some(*l),
        }
    }
}

fn plan(
    template: usize,
    kind: BowlKind,
    features: Features,
    form: Form,
    decor: Decor,
) -> Vec<Piece> {
    let adj = |c: Condition| match c {
        Condition::Size => size_words(kind.size),
        Condition::Shape => shape_words(kind.shape),
        Condition::Color => color_words(kind.color),
    };
    let order: &[Condition] = match form {
        Form::PreSizeColorShape => &[Condition::Size, Condition::Color, Condition::Shape],
        _ => &[Condition::Size, Condition::Shape, Condition::Color],
    };
    let mut adjs: Vec<Piece> = Vec::new();
    let named: Vec<Condition> = order
        .iter()
        .copied()
        .filter(|c| features.contains(*c))
        .collect();
    for (i, c) in named.iter().enumerate() {
        if form == Form::Post && i + 1 == named.len() && i > 0 {
            adjs.push(Piece::Lit("and"));
        }
        if *c == Condition::Color && decor.color_modifier {
            adjs.push(Piece::Choice(COLOR_MODIFIERS));
        }
        adjs.push(Piece::Choice(adj(*c)));
    }
    let mut out = Vec::new();
    if decor.prefix {
        out.push(Piece::Choice(PREFIXES));
    }
    for tok in TEMPLATES[template].text.split(' ') {
        if tok == "{tgt}" {
            match form {
                Form::Post if !adjs.is_empty() => {
                    out.push(Piece::Choice(NOUNS));
                    out.push(Piece::Lit("that"));
                    out.push(Piece::Lit("is"));
                    out.extend(adjs.iter().copied());
                }
                _ => {
                    out.extend(adjs.iter().copied());
                    out.push(Piece::Choice(NOUNS));
                }
            }
        } else if tok == "{obj}" && decor.object_adjective {
            out.push(Piece::Choice(object_adjectives()));
            out.push(Piece::Choice(OBJECTS));
        } else if let Some(l) = slot_lexicon(tok) {
            out.push(Piece::Choice(l));
        } else {
            out.push(Piece::Lit(tok));
        }
    }
    if decor.suffix {
        out.push(Piece::Choice(SUFFIXES));
    }
    out
}

fn render(plan: &[Piece], picks: &[usize], out: &mut String) {
    let mut k = 0;
    for (i, p) in plan.iter().enumerate() {
        if i > 0 {
            out.push(' ');
        }
        match p {
            Piece::Lit(w) => out.push_str(w),
            Piece::Choice(l) => {
                out.push_str(l.word(picks[k]));
                k += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use mpn_sim::{Color, Shape, Size};

    use super::*;

    #[test]
    fn templates_have_exactly_one_target_and_known_slots() {
        for tpl in &TEMPLATES {
            let toks: Vec<&str> = tpl.text.split(' ').collect();
            assert_eq!(
                toks.iter().filter(|t| **t == "{tgt}").count(),
                1,
                "{}",
                tpl.text
            );
            for tok in toks {
                assert!(!tok.is_empty(), "{}", tpl.text);
                if tok.starts_with('{') {
                    assert!(tok == "{tgt}" || slot_lexicon(tok).is_some(), "{tok}");
                }
            }
        }
        assert!(TEMPLATES.iter().filter(|t| !t.held_out).count() >= 25);
    }

    #[test]
    fn post_form_phrases() {
        let k = BowlKind::new(Size::Large, Shape::Round, Color::Red);
        let mut all = Vec::new();
        for_each_sentence(k, Features::ALL, Split::Train, |s| all.push(s.to_string()));
        assert!(all.contains(&"move towards the bowl that is large round and red".to_string()));
        assert!(all.contains(&"move towards the big crimson rounded dish".to_string()));
        assert!(all.contains(&"release the block over the large round red bowl".to_string()));
    }
}

#[cfg(test)]
mod samples {
    use rand::SeedableRng;

    use super::*;

    /// `cargo test -p mpn-data samples -- --ignored --nocapture` prints generated commands.
    #[test]
    #[ignore]
    fn print_samples() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for kind in mpn_sim::BowlKind::ALL.iter().take(10) {
            for f in Features::subsets().into_iter().skip(1) {
                for split in [Split::Train, Split::HeldOut] {
                    let i = describe_kind(*kind, f, split, &mut rng);
                    println!("{split:?} {:?}: {}", f, i.text);
                }
            }
        }
    }
}

#[cfg(test)]
mod lengths {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn generated_commands_have_at_most_max_command_words() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for i in 0..50_000usize {
            let kind = mpn_sim::BowlKind::ALL[i % 20];
            let f = Features::subsets()[(i / 20) % 8];
            let split = if i % 2 == 0 {
                Split::Train
            } else {
                Split::HeldOut
            };
            let s = describe_kind(kind, f, split, &mut rng);
            assert!(s.text.split(' ').count() <= MAX_COMMAND_WORDS, "{}", s.text);
        }
    }
}

/// A command for the scene naming `kinds[target]` minimally (as [`describe`] with no
/// condition, training vocabulary) with one of its bowl feature words misspelled
/// ([`misspell`]); the instruction's text is the misspelled one. Error when the minimal
/// command names no feature (a one-bowl scene) or no misspelling of its words exists.
pub fn describe_with_typo<R: Rng + ?Sized>(
    kinds: &[BowlKind],
    target: usize,
    rng: &mut R,
) -> Result<(Instruction, String, String)> {
    let mut ins = describe(kinds, target, None, Split::Train, rng)?;
    let words: Vec<&str> = ins.text.split(' ').collect();
    let object = object_words(&words, |_| false);
    let slots: Vec<usize> = (0..words.len())
        .filter(|&i| !object[i] && parse::is_feature_word(words[i]))
        .collect();
    let bad = |message: String| DataError::InvalidArgument {
        what: "typo",
        message,
    };
    if slots.is_empty() {
        return Err(bad(format!(
            "`{}` names no bowl feature to misspell",
            ins.text
        )));
    }
    let at = slots[rng.random_range(0..slots.len())];
    let original = words[at].to_string();
    let typo = misspell(&original, rng).ok_or_else(|| {
        bad(format!(
            "every one-edit neighbour of `{original}` is a word"
        ))
    })?;
    let mut out: Vec<String> = words.iter().map(|w| w.to_string()).collect();
    out[at] = typo.clone();
    ins.text = out.join(" ");
    Ok((ins, original, typo))
}
