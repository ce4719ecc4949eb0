//! GloVe loading: the shipped subset and the text format's error reporting.

use crate::glove;
use mpn_lang::{Error, Glove, GloveSource};
use std::io::Write;
use std::path::Path;

#[test]
fn the_shipped_subset_loads_with_known_values() {
    let g = glove();
    assert_eq!(g.dim(), 50);
    assert_eq!(g.len(), 50_012);
    assert_eq!(&g.words()[..4], ["the", ",", ".", "of"]);
    // First line of glove.6B.50d.txt: "the 0.418 0.24968 -0.41242 0.1217 0.34527 ...".
    let the = g.vector("the").unwrap();
    for (a, b) in the.iter().zip([0.418, 0.24968, -0.41242, 0.1217, 0.34527]) {
        assert!((a - b).abs() < 2e-3, "{a} vs {b} (f16 rounding only)");
    }
    assert!(
        g.vector("quadrilateral").is_some(),
        "rare required word kept"
    );
}

#[test]
fn every_required_word_is_in_the_subset() {
    let path = Glove::default_asset_dir().join("required_words.txt");
    let text = std::fs::read_to_string(path).unwrap();
    let g = glove();
    let missing: Vec<&str> = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .flat_map(str::split_whitespace)
        .filter(|w| g.index_of(&w.to_lowercase()).is_none())
        .collect();
    assert!(missing.is_empty(), "missing: {missing:?}");
}

fn write(dir: &Path, name: &str, content: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::File::create(&p)
        .unwrap()
        .write_all(content)
        .unwrap();
    p
}

#[test]
fn text_format_loads_and_skips_blank_lines() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "ok.txt",
        b"red 1 2 3\n\nbowl 4 5 6\r\nred 7 8 9\n",
    );
    let g = Glove::load_text(&p, None).unwrap();
    assert_eq!((g.len(), g.dim()), (2, 3));
    assert_eq!(g.vector("bowl"), Some(&[4f32, 5., 6.][..]));
    assert_eq!(
        g.vector("red"),
        Some(&[1f32, 2., 3.][..]),
        "first occurrence wins"
    );
    let src = GloveSource::Text {
        path: p,
        dim: Some(3),
    };
    let json = serde_json::to_string(&src).unwrap();
    let back: GloveSource = serde_json::from_str(&json).unwrap();
    assert_eq!(back.load().unwrap(), g);
}

#[test]
fn a_wrong_dimension_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "dim.txt", b"a 1 2 3\nb 4 5 6\nc 7 8\n");
    let err = Glove::load_text(&p, None).unwrap_err();
    match &err {
        Error::GloveDimension {
            path,
            line: 3,
            expected: 3,
            found: 2,
        } => assert_eq!(path, &p),
        other => panic!("{other:?}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("dim.txt:3:"), "{msg}");
    // An explicit dimension is checked from the first line on.
    let err = Glove::load_text(&p, Some(50)).unwrap_err();
    assert!(
        matches!(
            err,
            Error::GloveDimension {
                line: 1,
                expected: 50,
                found: 3,
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn a_broken_line_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    for (name, content, line) in [
        ("nan.txt", &b"a 1 2\nb 3 x\n"[..], 2),
        ("inf.txt", &b"a 1 2\nb 3 4\nc inf 1\n"[..], 3),
        ("utf8.txt", &b"a 1 2\n\xff\xfe 3 4\n"[..], 2),
    ] {
        let p = write(dir.path(), name, content);
        let err = Glove::load_text(&p, None).unwrap_err();
        assert!(
            matches!(&err, Error::GloveParse { line: l, .. } if *l == line),
            "{name}: {err:?}"
        );
        assert!(
            err.to_string().contains(&format!("{name}:{line}:")),
            "{err}"
        );
    }
    let p = write(dir.path(), "word_only.txt", b"a 1 2\nlonely\n");
    assert!(matches!(
        Glove::load_text(&p, None),
        Err(Error::GloveDimension {
            line: 2,
            found: 0,
            ..
        })
    ));
    let p = write(dir.path(), "empty.txt", b"\n\n");
    assert!(matches!(
        Glove::load_text(&p, None),
        Err(Error::GloveParse { .. })
    ));
    let missing = dir.path().join("nope.txt");
    assert!(matches!(
        Glove::load_text(&missing, None),
        Err(Error::Io { .. })
    ));
}

#[test]
fn an_inconsistent_subset_is_an_asset_error() {
    let dir = tempfile::tempdir().unwrap();
    let t = candle_core::Tensor::zeros((2, 4), candle_core::DType::F16, &candle_core::Device::Cpu)
        .unwrap();
    let tensors = std::collections::HashMap::from([("vectors".to_owned(), t)]);
    candle_core::safetensors::save(&tensors, dir.path().join(mpn_lang::SUBSET_VECTORS)).unwrap();
    write(dir.path(), mpn_lang::SUBSET_VOCAB, b"a\nb\nc\n");
    assert!(matches!(
        Glove::load_subset(dir.path()),
        Err(Error::Asset { .. })
    ));
    write(dir.path(), mpn_lang::SUBSET_VOCAB, b"a\nb\n");
    let g = Glove::load_subset(dir.path()).unwrap();
    assert_eq!((g.len(), g.dim()), (2, 4));
    write(dir.path(), mpn_lang::SUBSET_VOCAB, b"a\nb c\n");
    assert!(matches!(
        Glove::load_subset(dir.path()),
        Err(Error::GloveParse { line: 2, .. })
    ));
}
