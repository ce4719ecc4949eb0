//! GloVe word vectors: the compact subset shipped in `assets/glove/` and the standard text format.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

/// File name of the subset's vectors inside an asset directory.
pub const SUBSET_VECTORS: &str = "glove.6B.50d.subset.safetensors";
/// File name of the subset's vocabulary inside an asset directory.
pub const SUBSET_VOCAB: &str = "vocab.txt";
/// Name of the tensor in the subset's safetensors file.
pub const SUBSET_TENSOR: &str = "vectors";

/// Word vectors: `len()` distinct words, each with a `dim()`-dimensional f32 vector, in file
/// order (for GloVe: by decreasing corpus frequency).
#[derive(Debug, Clone, PartialEq)]
pub struct Glove {
    words: Vec<String>,
    /// Row-major `(len, dim)`.
    vectors: Vec<f32>,
    dim: usize,
    index: HashMap<String, usize>,
}

impl Glove {
    /// Builds word vectors from memory: `vectors` is row-major `(words.len(), dim)`.
    ///
    /// Errors ([`Error::Vectors`]): `dim == 0`, a length mismatch, an empty word or one
    /// containing whitespace, a non-finite value. A repeated word keeps its first vector.
    pub fn from_parts(words: Vec<String>, vectors: Vec<f32>, dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(Error::Vectors("dimension 0".into()));
        }
        if vectors.len() != words.len() * dim {
            return Err(Error::Vectors(format!(
                "{} values for {} words of dimension {dim}",
                vectors.len(),
                words.len()
            )));
        }
        if let Some(w) = words
            .iter()
            .find(|w| w.is_empty() || w.chars().any(char::is_whitespace))
        {
            return Err(Error::Vectors(format!(
                "word {w:?} is empty or contains whitespace"
            )));
        }
        if let Some(i) = vectors.iter().position(|v| !v.is_finite()) {
            return Err(Error::Vectors(format!(
                "non-finite value for word {:?}",
                words[i / dim]
            )));
        }
        let mut out = Self::empty(dim);
        for (w, v) in words.into_iter().zip(vectors.chunks_exact(dim)) {
            out.push(w, v);
        }
        Ok(out)
    }

    fn empty(dim: usize) -> Self {
        Self {
            words: Vec::new(),
            vectors: Vec::new(),
            dim,
            index: HashMap::new(),
        }
    }

    /// Appends a word unless already present (first occurrence wins).
    fn push(&mut self, word: String, v: &[f32]) {
        if self.index.contains_key(&word) {
            return;
        }
        self.index.insert(word.clone(), self.words.len());
        self.words.push(word);
        self.vectors.extend_from_slice(v);
    }

    /// The repository's asset directory `assets/glove/`, resolved at compile time from this
    /// crate's location (nothing is downloaded).
    pub fn default_asset_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/glove")
    }

    /// Loads the shipped subset from [`Self::default_asset_dir`].
    pub fn load_default() -> Result<Self> {
        Self::load_subset(Self::default_asset_dir())
    }

    /// Loads a subset directory: [`SUBSET_VECTORS`] (tensor [`SUBSET_TENSOR`], f16 or f32
    /// `(N, dim)`) and [`SUBSET_VOCAB`] (`N` words, one per line, in row order), as written
    /// by `scripts/glove/build_subset.py`.
    pub fn load_subset(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref();
        Self::load_subset_files(&dir.join(SUBSET_VECTORS), &dir.join(SUBSET_VOCAB))
    }

    /// [`Self::load_subset`] with explicit file paths.
    pub fn load_subset_files(vectors: &Path, vocab: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(vocab).map_err(|source| Error::Io {
            path: vocab.to_path_buf(),
            source,
        })?;
        let words: Vec<String> = text.lines().map(str::to_owned).collect();
        if let Some(i) = words
            .iter()
            .position(|w| w.is_empty() || w.chars().any(char::is_whitespace))
        {
            return Err(Error::GloveParse {
                path: vocab.to_path_buf(),
                line: i + 1,
                reason: format!("{:?} is not a single word", words[i]),
            });
        }
        let bytes = std::fs::read(vectors).map_err(|source| Error::Io {
            path: vectors.to_path_buf(),
            source,
        })?;
        let asset = |reason: String| Error::Asset {
            path: vectors.to_path_buf(),
            reason,
        };
        let tensors = candle_core::safetensors::load_buffer(&bytes, &candle_core::Device::Cpu)
            .map_err(|e| asset(format!("not a valid safetensors file: {e}")))?;
        let t = tensors
            .get(SUBSET_TENSOR)
            .ok_or_else(|| asset(format!("no tensor named {SUBSET_TENSOR:?}")))?;
        let (n, dim) = t.dims2().map_err(|_| {
            asset(format!(
                "tensor has shape {:?}, expected (N, dim)",
                t.dims()
            ))
        })?;
        if n != words.len() {
            return Err(asset(format!(
                "{n} vectors but {} words in {}",
                words.len(),
                vocab.display()
            )));
        }
        let flat = t
            .to_dtype(candle_core::DType::F32)
            .and_then(|t| t.flatten_all())
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(|e| asset(e.to_string()))?;
        Self::from_parts(words, flat, dim).map_err(|e| asset(e.to_string()))
    }

    /// Loads the standard GloVe text format, one `word v_1 … v_d` line per word (space or tab
    /// separated), e.g. the full `glove.6B.50d.txt`. With `dim = None` the dimension is taken
    /// from the first line. Empty lines are skipped; a repeated word keeps its first vector.
    ///
    /// Errors name the file and the 1-based line: [`Error::GloveDimension`] for a line with
    /// the wrong number of values, [`Error::GloveParse`] for a value that is not a finite
    /// number, a line that is not UTF-8 or a file without vectors; [`Error::Io`] if the file
    /// cannot be read.
    pub fn load_text(path: impl AsRef<Path>, dim: Option<usize>) -> Result<Self> {
        let path = path.as_ref();
        if dim == Some(0) {
            return Err(Error::InvalidConfig {
                field: "dim",
                reason: "must be positive".into(),
            });
        }
        let io = |source| Error::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut reader = BufReader::new(std::fs::File::open(path).map_err(io)?);
        let mut out: Option<Self> = dim.map(Self::empty);
        let (mut buf, mut values) = (Vec::new(), Vec::new());
        let mut line_no = 0;
        loop {
            buf.clear();
            if reader.read_until(b'\n', &mut buf).map_err(io)? == 0 {
                break;
            }
            line_no += 1;
            let parse = |reason: String| Error::GloveParse {
                path: path.to_path_buf(),
                line: line_no,
                reason,
            };
            let line = std::str::from_utf8(&buf).map_err(|e| parse(format!("not UTF-8: {e}")))?;
            let line = line.trim_end_matches(['\n', '\r']);
            let mut fields = line.split([' ', '\t']).filter(|f| !f.is_empty());
            let Some(word) = fields.next() else {
                continue; // empty line
            };
            values.clear();
            for (k, f) in fields.enumerate() {
                match f.parse::<f32>() {
                    Ok(v) if v.is_finite() => values.push(v),
                    _ => {
                        return Err(parse(format!(
                            "component {} of {word:?} is {f:?}, not a finite number",
                            k + 1
                        )))
                    }
                }
            }
            if values.is_empty() {
                return Err(Error::GloveDimension {
                    path: path.to_path_buf(),
                    line: line_no,
                    expected: out.as_ref().map_or(0, |g| g.dim),
                    found: 0,
                });
            }
            let glove = out.get_or_insert_with(|| Self::empty(values.len()));
            if values.len() != glove.dim {
                return Err(Error::GloveDimension {
                    path: path.to_path_buf(),
                    line: line_no,
                    expected: glove.dim,
                    found: values.len(),
                });
            }
            glove.push(word.to_owned(), &values);
        }
        out.filter(|g| !g.is_empty())
            .ok_or_else(|| Error::GloveParse {
                path: path.to_path_buf(),
                line: line_no,
                reason: "no word vectors in the file".into(),
            })
    }

    /// Number of words.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Whether there are no words.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// Vector dimension `l_w`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The words, in row order.
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// All vectors, row-major `(len, dim)`.
    pub fn vectors(&self) -> &[f32] {
        &self.vectors
    }

    /// Row of `word`, if known (exact match: GloVe 6B is lowercase).
    pub fn index_of(&self, word: &str) -> Option<usize> {
        self.index.get(word).copied()
    }

    /// The vector of `word`, if known.
    pub fn vector(&self, word: &str) -> Option<&[f32]> {
        self.index_of(word).map(|i| self.row(i))
    }

    /// The vector of row `i` (panics if `i >= len()`).
    pub fn row(&self, i: usize) -> &[f32] {
        &self.vectors[i * self.dim..(i + 1) * self.dim]
    }

    /// The mean of all vectors.
    pub fn mean_vector(&self) -> Vec<f32> {
        let mut m = vec![0f64; self.dim];
        for v in self.vectors.chunks_exact(self.dim) {
            for (a, x) in m.iter_mut().zip(v) {
                *a += f64::from(*x);
            }
        }
        let n = self.len().max(1) as f64;
        m.into_iter().map(|a| (a / n) as f32).collect()
    }

    /// A short fingerprint of the vocabulary (the word list and the dimension, not the
    /// values): `"<len>x<dim>-<FNV-1a 64 hex>"`. Tokenizer and embeddings must agree on it.
    pub fn fingerprint(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for w in &self.words {
            for b in w.bytes().chain([b'\n']) {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        }
        format!("{}x{}-{h:016x}", self.len(), self.dim)
    }
}

/// Where a checkpoint's word vectors come from (serialisable next to the tokenizer config).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "format", rename_all = "snake_case")]
pub enum GloveSource {
    /// A subset directory (see [`Glove::load_subset`]).
    Subset {
        /// The directory.
        dir: PathBuf,
    },
    /// A GloVe text file (see [`Glove::load_text`]).
    Text {
        /// The file.
        path: PathBuf,
        /// Expected dimension, or `None` to take it from the first line.
        dim: Option<usize>,
    },
}

impl GloveSource {
    /// The shipped subset, [`Glove::default_asset_dir`].
    pub fn default_subset() -> Self {
        Self::Subset {
            dir: Glove::default_asset_dir(),
        }
    }

    /// Loads the vectors.
    pub fn load(&self) -> Result<Glove> {
        match self {
            Self::Subset { dir } => Glove::load_subset(dir),
            Self::Text { path, dim } => Glove::load_text(path, *dim),
        }
    }
}

impl Default for GloveSource {
    fn default() -> Self {
        Self::default_subset()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_parts_checks_and_dedups() {
        let g = Glove::from_parts(
            vec!["a".into(), "b".into(), "a".into()],
            vec![1., 2., 3., 4., 5., 6.],
            2,
        )
        .unwrap();
        assert_eq!(g.len(), 2);
        assert_eq!(g.vector("a"), Some(&[1f32, 2.][..]));
        assert_eq!(g.mean_vector(), vec![2., 3.]);
        assert!(Glove::from_parts(vec!["a".into()], vec![1.], 2).is_err());
        assert!(Glove::from_parts(vec!["a b".into()], vec![1.], 1).is_err());
        assert!(Glove::from_parts(vec!["a".into()], vec![f32::NAN], 1).is_err());
        assert!(Glove::from_parts(vec![], vec![], 0).is_err());
    }

    #[test]
    fn fingerprint_depends_on_words_only() {
        let a = Glove::from_parts(vec!["x".into(), "y".into()], vec![1., 2.], 1).unwrap();
        let b = Glove::from_parts(vec!["x".into(), "y".into()], vec![3., 4.], 1).unwrap();
        let c = Glove::from_parts(vec!["y".into(), "x".into()], vec![1., 2.], 1).unwrap();
        assert_eq!(a.fingerprint(), b.fingerprint());
        assert_ne!(a.fingerprint(), c.fingerprint());
        assert!(a.fingerprint().starts_with("2x1-"));
    }
}
