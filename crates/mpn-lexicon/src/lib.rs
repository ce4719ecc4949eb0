//! The grounded lexicon: what public lexicons say a word means for the binning task's
//! features, as plain data.
//!
//! Static word embeddings place colour names poorly (GloVe puts *sapphire* next to *ruby*);
//! the XKCD colour survey and WordNet know better. The asset `assets/lexicon/grounded.tsv`
//! (built by `scripts/lexicon/build_grounded.py`; provenance in `assets/README.md`) gives a
//! word its survey colour in CIELAB, a size polarity (+1 large, −1 small), a shape class
//! (round, square) and, for size words, the degree and lemma (`bigger` → `big`). This crate
//! parses it ([`GroundedLexicon`], also [`GroundedLexicon::shipped`], embedded at compile
//! time) and turns an entry into the small feature vector ([`Grounding::features`])
//!
//! ```text
//! g = [is_colour, L/100, a/100, b/100, size, is_round, is_square, s_1 … s_k]
//! s_i = exp(−(ΔE₀₀(word, anchor_i) / 25)² / 2)
//! ```
//!
//! or, under [`ColourMetric::Chromatic`], chroma `C*/100` in place of `L/100` and ΔE₀₀
//! taken at equal lightness (hue and chroma decide a colour's class; lightness is a shade)
//!
//! that `mpn-lang` appends to a word's GloVe vector, the anchors being colours the caller
//! cares about (the bowls'). It depends on nothing of mpn: the sentence encoder, the
//! instruction generator and the evaluation's command reader all read the same lexicon.

mod error;
mod features;
mod lexicon;

pub use error::{LexiconError, Result};
pub use features::{chroma, delta_e2000, grounded_dim, srgb_to_lab, ColourMetric, Grounding};
pub use lexicon::{Degree, GroundedEntry, GroundedLexicon, ShapeClass, LAB_AB_MAX};

#[cfg(test)]
mod tests {
    use std::path::Path;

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
            metric: ColourMetric::Full,
        };
        let f = g.features(lex.get("navy"));
        assert_eq!(f.len(), 9);
        assert_eq!(f[0], 2.0);
        assert!(f[7] > f[8], "navy is nearer blue than red: {f:?}");
        assert_eq!(g.features(None), vec![0.0; 9]);
    }

    #[test]
    fn the_shipped_lexicon_parses() {
        let lex = GroundedLexicon::shipped();
        assert!(lex.len() > 400, "{}", lex.len());
        assert!(lex.get("sapphire").and_then(|e| e.lab).is_some());
        assert_eq!(lex.get("bigger").and_then(|e| e.size), Some(1.0));
        let dir = GroundedLexicon::default_asset_dir();
        assert_eq!(&GroundedLexicon::load(&dir).unwrap(), lex);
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

    /// Found by the `lexicon` fuzz target: b* = 30278.2 was accepted and CIEDE2000 gave NaN.
    #[test]
    fn colours_outside_cielab_are_refused_and_the_extremes_stay_finite() {
        for (row, what) in [
            ("navy\t20\t10\t30278.2", "b*"),
            ("navy\t-1\t10\t-40", "L*"),
            ("navy\t20\t-129\t-40", "a*"),
        ] {
            let bad = TSV.replace("navy\t20\t10\t-40", row);
            let e = GroundedLexicon::default()
                .extend_from_tsv(&bad, Path::new("lex.tsv"), true)
                .unwrap_err()
                .to_string();
            assert!(e.contains("lex.tsv:4") && e.contains(what), "{e}");
        }
        for metric in [ColourMetric::Full, ColourMetric::Chromatic] {
            let g = Grounding {
                anchors: vec![[215, 40, 40], [40, 80, 215]],
                scale: 4.0,
                metric,
            };
            extremes_stay_finite(&g);
        }
    }

    fn extremes_stay_finite(g: &Grounding) {
        for (l, a, b) in [
            (0, -128, -128),
            (100, 128, 128),
            (0, 128, -128),
            (100, -128, 128),
        ] {
            let row = format!("navy\t{l}\t{a}\t{b}");
            let mut lex = GroundedLexicon::default();
            lex.extend_from_tsv(
                &TSV.replace("navy\t20\t10\t-40", &row),
                Path::new("t"),
                true,
            )
            .unwrap();
            let f = g.features(lex.get("navy"));
            assert!(f.iter().all(|v| v.is_finite()), "{row}: {f:?}");
        }
    }

    /// A dark pink (XKCD's magenta, L* 42) is as near the red bowl as the pink one when
    /// lightness counts, and clearly pink when it does not; a dark blue stays blue.
    #[test]
    fn the_chromatic_metric_reads_a_shade_as_its_hue() {
        // The renderer's red, blue and pink bowls.
        let anchors = vec![[215, 40, 40], [40, 80, 215], [245, 120, 200]];
        let lex = GroundedLexicon::shipped();
        let sims = |metric, w: &str| {
            let g = Grounding {
                anchors: anchors.clone(),
                scale: 1.0,
                metric,
            };
            g.features(lex.get(w))[7..].to_vec()
        };
        let full = sims(ColourMetric::Full, "magenta");
        let chroma = sims(ColourMetric::Chromatic, "magenta");
        assert!((full[2] - full[0]).abs() < 0.05, "{full:?}");
        assert!(chroma[2] > chroma[0] + 0.2, "{chroma:?}");
        for (w, class) in [("navy", 1), ("crimson", 0), ("sapphire", 1), ("scarlet", 0)] {
            let s = sims(ColourMetric::Chromatic, w);
            let best = (0..3).max_by(|&i, &j| s[i].total_cmp(&s[j])).unwrap();
            assert_eq!(best, class, "{w}: {s:?}");
        }
        let g = Grounding {
            anchors,
            scale: 1.0,
            metric: ColourMetric::Chromatic,
        };
        let navy = g.features(lex.get("navy"));
        let lab = lex.get("navy").unwrap().lab.unwrap();
        assert!(
            (navy[1] - features::chroma(lab) / 100.0).abs() < 1e-6,
            "{navy:?}"
        );
    }
}
