//! How far the frozen word vectors alone carry a held-out feature synonym
//! ([`mpn_train::similarity`]): for every held-out colour / size / shape word, the cosine
//! similarity to each class's training synonyms and whether its own class is nearest.
//!
//! ```sh
//! cargo run --release -p mpn-train --example heldout_similarity [-- --grounded] [--json]
//! ```

use mpn_train::similarity::heldout_similarity;
use mpn_train::vocab::{Language, LanguageSpec, Vectors};

fn main() -> anyhow::Result<()> {
    let json = std::env::args().any(|a| a == "--json");
    let spec = LanguageSpec {
        vectors: if std::env::args().any(|a| a == "--grounded") {
            Vectors::Grounded
        } else {
            Vectors::Glove
        },
        ..LanguageSpec::default()
    };
    let language = Language::load(&spec)?;
    let r = heldout_similarity(language.vectors())?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    for w in &r.words {
        let cells: Vec<String> = w
            .similarity
            .iter()
            .map(|c| format!("{} {:.2}/{:.2}", c.class, c.mean, c.max))
            .collect();
        println!(
            "{:6} {:14} → {:7} nearest {:7} {} | {}",
            w.attribute,
            w.word,
            w.class,
            w.nearest_by_mean,
            if w.resolvable { "✔" } else { "✘" },
            cells.join(", ")
        );
    }
    println!(
        "{} of {} held-out feature words are nearest (mean cosine) to their own class's training synonyms ({:?} vectors)",
        r.resolvable, r.total, spec.vectors
    );
    Ok(())
}
