//! The lexicon files: word → [`GroundedEntry`], parsed strictly.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::{LexiconError, Result};

/// Largest |a*| or |b*| a lexicon colour may have (sRGB spans about −108…98).
pub const LAB_AB_MAX: f32 = 128.0;

const SHIPPED_TSV: &str = include_str!("../../../assets/lexicon/grounded.tsv");
const SHIPPED_OOV_TSV: &str = include_str!("../../../assets/lexicon/grounded_oov.tsv");

/// The shape class a lexicon gives a word.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShapeClass {
    /// Round, circular, cylindrical, …
    Round,
    /// Square, rectangular, boxy, …
    Square,
}

/// Degree of a size adjective.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Degree {
    /// `big`.
    Positive,
    /// `bigger`.
    Comparative,
    /// `biggest`.
    Superlative,
}

/// What the lexicons say about one word.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundedEntry {
    /// CIELAB (D65) of the word's survey colour, if it names a colour.
    pub lab: Option<[f32; 3]>,
    /// +1 large, −1 small.
    pub size: Option<f32>,
    /// Round or square.
    pub shape: Option<ShapeClass>,
    /// Degree of a size word.
    pub degree: Option<Degree>,
    /// Lemma of an inflected form (`bigger` → `big`); the word itself otherwise.
    pub base: String,
    /// Whether GloVe has the word (rows of `grounded.tsv`, not `grounded_oov.tsv`).
    pub in_glove: bool,
}

/// The grounded lexicon: word → [`GroundedEntry`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroundedLexicon {
    entries: BTreeMap<String, GroundedEntry>,
}

/// Format version written in the lexicon's first comment line.
const FORMAT: &str = "format 1";
const COLUMNS: [&str; 9] = [
    "word", "color_L", "color_a", "color_b", "size", "shape", "degree", "base", "sources",
];

impl GroundedLexicon {
    /// The shipped lexicon directory, `assets/lexicon/` of the workspace.
    pub fn default_asset_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/lexicon")
    }

    /// The shipped lexicon, embedded at compile time (no file is read at run time).
    pub fn shipped() -> &'static GroundedLexicon {
        static LEX: std::sync::OnceLock<GroundedLexicon> = std::sync::OnceLock::new();
        LEX.get_or_init(|| {
            let mut lex = GroundedLexicon::default();
            for (text, name, in_glove) in [
                (SHIPPED_TSV, "assets/lexicon/grounded.tsv", true),
                (SHIPPED_OOV_TSV, "assets/lexicon/grounded_oov.tsv", false),
            ] {
                // The shipped files are checked by this crate's tests; a broken one is a
                // build defect, and an empty lexicon is the safe fallback.
                if lex
                    .extend_from_tsv(text, Path::new(name), in_glove)
                    .is_err()
                {
                    return GroundedLexicon::default();
                }
            }
            lex
        })
    }

    /// Loads `grounded.tsv` and `grounded_oov.tsv` from `dir`.
    pub fn load(dir: &Path) -> Result<Self> {
        let mut lex = GroundedLexicon::default();
        for (name, in_glove) in [("grounded.tsv", true), ("grounded_oov.tsv", false)] {
            let path = dir.join(name);
            let text = std::fs::read_to_string(&path).map_err(|e| LexiconError::Io {
                path: path.clone(),
                source: e,
            })?;
            lex.extend_from_tsv(&text, &path, in_glove)?;
        }
        Ok(lex)
    }

    /// Parses one lexicon file (`path` names it in errors). Strict: the header row, every
    /// column, numbers, classes and duplicate words are checked.
    pub fn extend_from_tsv(&mut self, text: &str, path: &Path, in_glove: bool) -> Result<()> {
        let bad = |line: usize, reason: String| LexiconError::Parse {
            path: path.to_path_buf(),
            line,
            reason,
        };
        let mut header_seen = false;
        let mut format_seen = false;
        for (i, line) in text.lines().enumerate() {
            let n = i + 1;
            if let Some(comment) = line.strip_prefix('#') {
                format_seen |= comment.contains(FORMAT);
                continue;
            }
            if line.is_empty() {
                continue;
            }
            let cells: Vec<&str> = line.split('\t').collect();
            if !header_seen {
                if cells != COLUMNS {
                    return Err(bad(
                        n,
                        format!("expected the header {COLUMNS:?}, found {cells:?}"),
                    ));
                }
                if !format_seen {
                    return Err(bad(n, format!("not a grounded lexicon of {FORMAT}")));
                }
                header_seen = true;
                continue;
            }
            if cells.len() != COLUMNS.len() {
                return Err(bad(
                    n,
                    format!("{} fields, expected {}", cells.len(), COLUMNS.len()),
                ));
            }
            let word = cells[0];
            if word.is_empty() || !word.bytes().all(|b| b.is_ascii_lowercase()) {
                return Err(bad(
                    n,
                    format!("word `{word}` is not lowercase ASCII letters"),
                ));
            }
            let num = |col: usize| -> Result<Option<f32>> {
                let c = cells[col];
                if c.is_empty() {
                    return Ok(None);
                }
                c.parse::<f32>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .map(Some)
                    .ok_or_else(|| {
                        bad(
                            n,
                            format!("`{}` of `{word}` is not a number: `{c}`", COLUMNS[col]),
                        )
                    })
            };
            let lab = match (num(1)?, num(2)?, num(3)?) {
                // CIELAB of any sRGB colour lies well inside these bounds; values far
                // outside them make CIEDE2000 overflow to NaN.
                (Some(l), Some(a), Some(b))
                    if !(0.0..=100.0).contains(&l)
                        || !(-LAB_AB_MAX..=LAB_AB_MAX).contains(&a)
                        || !(-LAB_AB_MAX..=LAB_AB_MAX).contains(&b) =>
                {
                    return Err(bad(
                        n,
                        format!(
                            "colour of `{word}` is not CIELAB: L* {l} must be in 0…100, a* {a} and b* {b} in ±{LAB_AB_MAX}"
                        ),
                    ));
                }
                (Some(l), Some(a), Some(b)) => Some([l, a, b]),
                (None, None, None) => None,
                _ => return Err(bad(n, format!("`{word}` has a partial colour"))),
            };
            let size = match cells[4] {
                "" => None,
                "+1" | "1" => Some(1.0),
                "-1" => Some(-1.0),
                other => {
                    return Err(bad(
                        n,
                        format!("size of `{word}` must be +1 or -1, not `{other}`"),
                    ))
                }
            };
            let shape = match cells[5] {
                "" => None,
                "round" => Some(ShapeClass::Round),
                "square" => Some(ShapeClass::Square),
                other => {
                    return Err(bad(
                        n,
                        format!("shape of `{word}` must be round or square, not `{other}`"),
                    ))
                }
            };
            let degree = match cells[6] {
                "" => None,
                "positive" => Some(Degree::Positive),
                "comparative" => Some(Degree::Comparative),
                "superlative" => Some(Degree::Superlative),
                other => return Err(bad(n, format!("degree of `{word}` is `{other}`"))),
            };
            let base = if cells[7].is_empty() { word } else { cells[7] };
            let entry = GroundedEntry {
                lab,
                size,
                shape,
                degree,
                base: base.to_string(),
                in_glove,
            };
            if self.entries.insert(word.to_string(), entry).is_some() {
                return Err(bad(n, format!("`{word}` is listed twice")));
            }
        }
        if !header_seen {
            return Err(bad(0, "no header row: not a grounded lexicon".into()));
        }
        Ok(())
    }

    /// The entry of `word`.
    pub fn get(&self, word: &str) -> Option<&GroundedEntry> {
        self.entries.get(word)
    }

    /// Every word, sorted.
    pub fn words(&self) -> impl Iterator<Item = &str> + '_ {
        self.entries.keys().map(String::as_str)
    }

    /// Number of words.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the lexicon is empty.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}
