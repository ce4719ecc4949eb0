//! The generator's vocabulary: synonym lexicons per slot and bowl feature, each split into
//! training and held-out words, the optional decorations people add (politeness, colour
//! modifiers, words about the carried object), and the sentence templates.

use std::sync::OnceLock;

use mpn_sim::{Color, Shape, Size};

use super::morphology::degree_forms;

/// A synonym list, split into the words training may use and the held-out ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lexicon {
    /// Words training sentences use.
    pub train: &'static [&'static str],
    /// Words only held-out sentences use.
    pub held_out: &'static [&'static str],
}

impl Lexicon {
    /// Number of words in both parts.
    pub fn len(&self) -> usize {
        self.train.len() + self.held_out.len()
    }

    /// Whether both parts are empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Word `i` of `train ++ held_out`.
    pub(crate) fn word(&self, i: usize) -> &'static str {
        if i < self.train.len() {
            self.train[i]
        } else {
            self.held_out[i - self.train.len()]
        }
    }

    /// Whether word `i` of `train ++ held_out` is held out.
    pub(crate) fn is_held_out(&self, i: usize) -> bool {
        i >= self.train.len()
    }

    /// All words, train first.
    pub fn words(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.train.iter().chain(self.held_out).copied()
    }
}

/// Verbs for moving the arm somewhere (`{move}` slot).
pub const MOVE_VERBS: Lexicon = Lexicon {
    train: &["move", "go", "head", "navigate", "travel", "steer"],
    held_out: &["proceed"],
};
/// Verbs for letting the object fall (`{drop}` slot).
pub const DROP_VERBS: Lexicon = Lexicon {
    train: &["drop", "release", "dump", "deposit", "toss"],
    held_out: &["unload"],
};
/// Verbs for placing the object (`{put}` slot).
pub const PUT_VERBS: Lexicon = Lexicon {
    train: &["put", "place", "set", "position", "lower"],
    held_out: &["insert"],
};
/// Verbs for bringing the object somewhere (`{carry}` slot).
pub const CARRY_VERBS: Lexicon = Lexicon {
    train: &["bring", "carry", "take", "deliver", "transfer"],
    held_out: &["transport"],
};
/// The carried object (`{obj}` slot).
pub const OBJECTS: Lexicon = Lexicon {
    train: &["cube", "block", "object", "item"],
    held_out: &["brick"],
};
/// The container noun of the target phrase.
pub const NOUNS: Lexicon = Lexicon {
    train: &[
        "bowl",
        "basin",
        "dish",
        "container",
        "pot",
        "bin",
        "tub",
        "receptacle",
        "one",
    ],
    held_out: &["vessel"],
};

/// Politeness and filler before an imperative command (optional `{pre}` decoration).
pub const PREFIXES: Lexicon = Lexicon {
    train: &[
        "please",
        "could you",
        "can you",
        "now",
        "okay",
        "just",
        "okay now",
        "would you please",
    ],
    held_out: &["kindly", "would you kindly"],
};
/// Politeness after an imperative command (optional decoration).
pub const SUFFIXES: Lexicon = Lexicon {
    train: &["please", "thanks", "now"],
    held_out: &["cheers"],
};
/// Words that shade a colour without changing which colour it is (optional decoration
/// before a colour adjective: `dark blue`).
pub const COLOR_MODIFIERS: Lexicon = Lexicon {
    train: &["dark", "light", "bright"],
    held_out: &["pale", "deep"],
};

/// Adjectives that may describe the carried object (`the red cube`): every training
/// colour and size word. They are distractors — they never name the target — so only
/// training words are used, in both splits.
pub fn object_adjectives() -> Lexicon {
    static L: OnceLock<Lexicon> = OnceLock::new();
    *L.get_or_init(|| {
        let mut words: Vec<&'static str> = Vec::new();
        for c in Color::ALL {
            words.extend(color_words(c).train);
        }
        for s in Size::ALL {
            words.extend(size_words(s).train);
        }
        Lexicon {
            train: Box::leak(words.into_boxed_slice()),
            held_out: &[],
        }
    })
}

/// Synonyms of a colour.
pub fn color_words(c: Color) -> Lexicon {
    match c {
        Color::Red => Lexicon {
            train: &["red", "crimson", "ruby", "cherry", "reddish"],
            held_out: &["scarlet"],
        },
        Color::Green => Lexicon {
            train: &["green", "lime", "jade", "greenish"],
            held_out: &["emerald"],
        },
        Color::Blue => Lexicon {
            train: &["blue", "navy", "cobalt", "azure", "bluish"],
            held_out: &["sapphire"],
        },
        Color::Yellow => Lexicon {
            train: &["yellow", "golden", "lemon", "mustard", "yellowish"],
            held_out: &["amber"],
        },
        Color::Pink => Lexicon {
            train: &["pink", "rose", "fuchsia", "salmon", "pinkish"],
            held_out: &["magenta"],
        },
    }
}

/// Synonyms of a size, with the comparative and superlative forms of each that the
/// grounded lexicon lists (`bigger`, `smallest`, …; see the `morphology` module). A form is
/// held out when its base word is, and the superlative of the first (canonical) word of
/// each size is held out too (`largest`, `smallest`), so held-out commands test degree
/// forms the network never saw.
pub fn size_words(s: Size) -> Lexicon {
    static L: OnceLock<[Lexicon; 2]> = OnceLock::new();
    L.get_or_init(|| Size::ALL.map(|s| with_degree_forms(base_size_words(s))))[s.index()]
}

fn with_degree_forms(base: Lexicon) -> Lexicon {
    let mut train = base.train.to_vec();
    let mut held_out = base.held_out.to_vec();
    for f in degree_forms() {
        if !base.words().any(|w| w == f.base) {
            continue;
        }
        if base.held_out.contains(&f.base) || (f.superlative && base.train.first() == Some(&f.base))
        {
            held_out.push(f.word);
        } else {
            train.push(f.word);
        }
    }
    // Built once per process (a `OnceLock`), so the two small leaks are bounded.
    Lexicon {
        train: Box::leak(train.into_boxed_slice()),
        held_out: Box::leak(held_out.into_boxed_slice()),
    }
}

fn base_size_words(s: Size) -> Lexicon {
    match s {
        Size::Large => Lexicon {
            train: &["large", "big", "giant", "massive"],
            held_out: &["huge"],
        },
        Size::Small => Lexicon {
            train: &["small", "little", "tiny", "mini"],
            held_out: &["miniature"],
        },
    }
}

/// Synonyms of a shape.
pub fn shape_words(s: Shape) -> Lexicon {
    match s {
        Shape::Round => Lexicon {
            train: &["round", "rounded", "cylindrical"],
            held_out: &["circular"],
        },
        Shape::Square => Lexicon {
            train: &["square", "squared", "rectangular", "boxy"],
            held_out: &["quadrilateral"],
        },
    }
}

/// Every lexicon: the slot fillers, the nouns, the decorations, then each colour's, size's
/// and shape's.
pub(crate) fn all_lexicons() -> Vec<Lexicon> {
    let mut lexicons = vec![
        MOVE_VERBS,
        DROP_VERBS,
        PUT_VERBS,
        CARRY_VERBS,
        OBJECTS,
        NOUNS,
        PREFIXES,
        SUFFIXES,
        COLOR_MODIFIERS,
    ];
    lexicons.extend(Color::ALL.map(color_words));
    lexicons.extend(Size::ALL.map(size_words));
    lexicons.extend(Shape::ALL.map(shape_words));
    lexicons
}

/// Literal words of target phrases in the post-nominal form.
pub(crate) const PHRASE_WORDS: [&str; 3] = ["that", "is", "and"];

/// A sentence template: words separated by single spaces; `{move}`, `{drop}`, `{put}`,
/// `{carry}` and `{obj}` are filled from [`MOVE_VERBS`], [`DROP_VERBS`], [`PUT_VERBS`],
/// [`CARRY_VERBS`] and [`OBJECTS`]; `{tgt}` becomes the target phrase (noun + adjectives).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Template {
    /// The template text.
    pub text: &'static str,
    /// Whether only held-out sentences use it.
    pub held_out: bool,
}

const fn t(text: &'static str) -> Template {
    Template {
        text,
        held_out: false,
    }
}

const fn h(text: &'static str) -> Template {
    Template {
        text,
        held_out: true,
    }
}

/// Every template; [`Instruction::template`](super::Instruction::template) indexes this list.
pub const TEMPLATES: [Template; 34] = [
    t("{move} towards the {tgt}"),
    t("{move} toward the {tgt}"),
    t("{move} to the {tgt}"),
    t("{move} over the {tgt}"),
    t("{move} above the {tgt}"),
    t("{drop} the {obj} into the {tgt}"),
    t("{drop} the {obj} in the {tgt}"),
    t("{drop} the {obj} over the {tgt}"),
    t("{drop} it into the {tgt}"),
    t("{drop} it in the {tgt}"),
    t("{put} the {obj} into the {tgt}"),
    t("{put} the {obj} in the {tgt}"),
    t("{put} it in the {tgt}"),
    t("{put} it into the {tgt}"),
    t("{put} the {obj} inside the {tgt}"),
    t("{carry} the {obj} to the {tgt}"),
    t("{carry} it to the {tgt}"),
    t("{carry} the {obj} over to the {tgt}"),
    t("{carry} the {obj} into the {tgt}"),
    t("please {drop} the {obj} into the {tgt}"),
    t("please {put} it in the {tgt}"),
    t("{move} to the {tgt} and {drop} the {obj}"),
    t("{move} over the {tgt} and {drop} it"),
    t("{drop} the {obj} once you are above the {tgt}"),
    t("i want the {obj} in the {tgt}"),
    t("the {obj} belongs in the {tgt}"),
    t("can you {put} the {obj} in the {tgt}"),
    t("the {obj} goes into the {tgt}"),
    h("{drop} the {obj} into the {tgt} please"),
    h("your task is to {put} the {obj} in the {tgt}"),
    h("aim for the {tgt} and {drop} the {obj}"),
    h("the {tgt} should get the {obj}"),
    h("could you {carry} it over to the {tgt}"),
    h("{move} above the {tgt} then {drop} the {obj}"),
];

pub(crate) fn slot_lexicon(token: &str) -> Option<Lexicon> {
    match token {
        "{move}" => Some(MOVE_VERBS),
        "{drop}" => Some(DROP_VERBS),
        "{put}" => Some(PUT_VERBS),
        "{carry}" => Some(CARRY_VERBS),
        "{obj}" => Some(OBJECTS),
        _ => None,
    }
}
