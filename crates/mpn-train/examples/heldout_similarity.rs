//! How far the frozen GloVe vectors alone can carry a held-out feature synonym.
//!
//! For every held-out colour / size / shape word of the instruction generator, prints the
//! cosine similarity to each class's *training* synonyms (mean and max) and whether the
//! class with the highest mean similarity is the right one. A word whose vector is nearer
//! another class's training words cannot be resolved by any network that reads only the
//! frozen vectors and never saw the word — this bounds `heldout_words`.
//!
//! ```sh
//! cargo run --release -p mpn-train --example heldout_similarity [-- --json]
//! ```

use mpn_data::instruct::{color_words, shape_words, size_words, Lexicon};
use mpn_lang::Glove;
use mpn_sim::{Color, Shape, Size};

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum();
    let na: f64 = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    dot / (na * nb).max(1e-12)
}

fn main() -> anyhow::Result<()> {
    let json = std::env::args().any(|a| a == "--json");
    let glove = Glove::load_default()?;
    let vec_of = |w: &str| {
        glove
            .vector(w)
            .ok_or_else(|| anyhow::anyhow!("`{w}` is not in the GloVe subset"))
    };
    let attributes: Vec<(&str, Vec<(String, Lexicon)>)> = vec![
        (
            "color",
            Color::ALL
                .iter()
                .map(|c| (format!("{c:?}").to_lowercase(), color_words(*c)))
                .collect(),
        ),
        (
            "size",
            Size::ALL
                .iter()
                .map(|s| (format!("{s:?}").to_lowercase(), size_words(*s)))
                .collect(),
        ),
        (
            "shape",
            Shape::ALL
                .iter()
                .map(|s| (format!("{s:?}").to_lowercase(), shape_words(*s)))
                .collect(),
        ),
    ];
    let mut rows = Vec::new();
    let (mut resolvable, mut total) = (0, 0);
    for (attribute, classes) in &attributes {
        for (class, lexicon) in classes {
            for &word in lexicon.held_out {
                let v = vec_of(word)?;
                let mut per_class = Vec::new();
                for (other, lex) in classes {
                    let sims: Vec<f64> = lex
                        .train
                        .iter()
                        .map(|w| Ok(cosine(v, vec_of(w)?)))
                        .collect::<anyhow::Result<_>>()?;
                    let mean = sims.iter().sum::<f64>() / sims.len() as f64;
                    let max = sims.iter().cloned().fold(f64::MIN, f64::max);
                    per_class.push((other.clone(), mean, max));
                }
                let nearest = per_class
                    .iter()
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|c| c.0.clone())
                    .unwrap_or_default();
                let ok = &nearest == class;
                total += 1;
                resolvable += usize::from(ok);
                rows.push(serde_json::json!({
                    "attribute": attribute, "word": word, "class": class,
                    "nearest_by_mean": nearest, "resolvable": ok,
                    "similarity": per_class.iter().map(|(c, mean, max)| serde_json::json!({
                        "class": c, "mean": (mean * 1000.0).round() / 1000.0,
                        "max": (max * 1000.0).round() / 1000.0 })).collect::<Vec<_>>(),
                }));
                if !json {
                    let cells: Vec<String> = per_class
                        .iter()
                        .map(|(c, mean, max)| format!("{c} {mean:.2}/{max:.2}"))
                        .collect();
                    println!(
                        "{attribute:6} {word:14} → {class:7} nearest {nearest:7} {} | {}",
                        if ok { "✔" } else { "✘" },
                        cells.join(", ")
                    );
                }
            }
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "resolvable": resolvable, "total": total, "words": rows }))?
        );
    } else {
        println!("{resolvable} of {total} held-out feature words are nearest (mean cosine) to their own class's training synonyms");
    }
    Ok(())
}
