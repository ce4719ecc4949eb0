//! Grounded word features: what public lexicons say a word means, as a few numbers next to
//! its GloVe vector.
//!
//! Static embeddings place colour names poorly (GloVe puts *sapphire* next to *ruby*); the
//! XKCD colour survey and WordNet know better. The asset `assets/lexicon/grounded.tsv`
//! (built by `scripts/lexicon/build_grounded.py`, provenance in `assets/README.md`) gives a
//! word its survey colour in CIELAB, a size polarity (+1 large, −1 small) and a shape class
//! (round, square) where the lexicons know one. [`ground`] turns a [`Glove`] into one whose
//! every vector is `[glove ; scale · g(word)]` with
//!
//! ```text
//! g = [is_colour, L/100, a/100, b/100, size, is_round, is_square, s_1 … s_k]
//! s_i = exp(−(ΔE₀₀(word, anchor_i) / 25)² / 2)
//! ```
//!
//! zero where the lexicon is silent. The anchors are colours the caller cares about (the
//! task's bowl colours, in sRGB): the similarities let a network read "which of these
//! colours is it" linearly, while the raw CIELAB keeps words between anchors apart. Words
//! the lexicon knows but GloVe lacks (`grounded_oov.tsv`) are added with a zero GloVe part.
//! Nothing here knows the task's classes: the lexicons decide what a word means.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use palette::color_difference::Ciede2000;
use palette::{IntoColor, Lab, Srgb};
use serde::{Deserialize, Serialize};

use crate::glove::Glove;
use crate::{Error, Result};

/// The shape class a lexicon gives a word.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeClass {
    /// Round, circular, cylindrical, …
    Round,
    /// Square, rectangular, boxy, …
    Square,
}

/// Degree of a size adjective.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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

    /// Loads `grounded.tsv` and `grounded_oov.tsv` from `dir`.
    pub fn load(dir: &Path) -> Result<Self> {
        let mut lex = GroundedLexicon::default();
        for (name, in_glove) in [("grounded.tsv", true), ("grounded_oov.tsv", false)] {
            let path = dir.join(name);
            let text = std::fs::read_to_string(&path).map_err(|e| Error::Io {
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
        let bad = |line: usize, reason: String| Error::GloveParse {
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
    pub fn words(&self) -> impl Iterator<Item = &str> {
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

/// How [`ground`] builds the grounded part of each vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Grounding {
    /// Colours the similarities `s_i` are measured to, sRGB.
    pub anchors: Vec<[u8; 3]>,
    /// Multiplies the grounded part (GloVe vectors have norm ≈ 5; the features ≈ 1).
    pub scale: f32,
}

/// Grounded features per entry: 7 + number of anchors.
pub fn grounded_dim(anchors: usize) -> usize {
    7 + anchors
}

/// CIELAB (D65) of an sRGB colour.
pub fn srgb_to_lab(rgb: [u8; 3]) -> [f32; 3] {
    let lab: Lab = Srgb::new(rgb[0], rgb[1], rgb[2])
        .into_format::<f32>()
        .into_linear()
        .into_color();
    [lab.l, lab.a, lab.b]
}

/// CIEDE2000 colour difference of two CIELAB colours.
pub fn delta_e2000(a: [f32; 3], b: [f32; 3]) -> f32 {
    let lab = |c: [f32; 3]| Lab::<palette::white_point::D65, f32>::new(c[0], c[1], c[2]);
    lab(a).difference(lab(b))
}

impl Grounding {
    /// The grounded part `scale · g` of a word's vector (zeros for `None`).
    pub fn features(&self, entry: Option<&GroundedEntry>) -> Vec<f32> {
        let mut g = vec![0f32; grounded_dim(self.anchors.len())];
        let Some(e) = entry else {
            return g;
        };
        if let Some(lab) = e.lab {
            g[0] = 1.0;
            g[1] = lab[0] / 100.0;
            g[2] = lab[1] / 100.0;
            g[3] = lab[2] / 100.0;
            for (i, a) in self.anchors.iter().enumerate() {
                let de = delta_e2000(lab, srgb_to_lab(*a)) / 25.0;
                g[7 + i] = (-0.5 * de * de).exp();
            }
        }
        g[4] = e.size.unwrap_or(0.0);
        g[5] = (e.shape == Some(ShapeClass::Round)) as u8 as f32;
        g[6] = (e.shape == Some(ShapeClass::Square)) as u8 as f32;
        for v in &mut g {
            *v *= self.scale;
        }
        g
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    const TSV: &str =
        "# x format 1\nword\tcolor_L\tcolor_a\tcolor_b\tsize\tshape\tdegree\tbase\tsources\n\
        big\t\t\t\t+1\t\tpositive\tbig\twordnet\n\
        navy\t20\t10\t-40\t\t\t\tnavy\txkcd\n";

    #[test]
    fn parses_and_grounds() {
        let mut lex = GroundedLexicon::default();
        lex.extend_from_tsv(TSV, Path::new("t.tsv"), true).unwrap();
        assert_eq!(lex.get("big").unwrap().size, Some(1.0));
        let g = Grounding {
            anchors: vec![[40, 80, 215], [215, 40, 40]],
            scale: 2.0,
        };
        let f = g.features(lex.get("navy"));
        assert_eq!(f.len(), 9);
        assert_eq!(f[0], 2.0);
        assert!(f[7] > f[8], "navy is nearer blue than red: {f:?}");
        assert_eq!(g.features(None), vec![0.0; 9]);
    }

    #[test]
    fn bad_rows_name_the_file_and_line() {
        let mut lex = GroundedLexicon::default();
        let bad = TSV.replace("+1", "+2");
        let e = lex
            .extend_from_tsv(&bad, Path::new("lex.tsv"), true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("lex.tsv:3") && e.contains("big"), "{e}");
        let e = GroundedLexicon::default()
            .extend_from_tsv("word\n", Path::new("x.tsv"), true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.tsv:1"), "{e}");
    }
}
