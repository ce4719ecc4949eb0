//! Fits a DMP to a demonstration CSV and writes the reproduced trajectory.
//!
//! `cargo run --release -p mpn-dmp --example fit -- --demo demo.csv --dt 0.01 --basis 25 --out rollout.csv`
//!
//! The CSV has one row per time step and one column per DOF; a header row is optional
//! (detected when its first field is not a number) and is copied to the output.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use candle_core::{DType, Device, Tensor};
use clap::Parser;
use mpn_dmp::{Dmp, DmpConfig};

#[derive(Parser)]
#[command(about = "Fit a DMP to a demo CSV and write the reproduced trajectory")]
struct Args {
    /// Demonstration CSV: one row per step, one column per DOF.
    #[arg(long)]
    demo: PathBuf,
    /// Time between rows, seconds.
    #[arg(long)]
    dt: f64,
    /// Basis functions per DOF.
    #[arg(long, default_value_t = 25)]
    basis: usize,
    /// Ridge regularisation, relative to the normal equations' mean diagonal.
    #[arg(long, default_value_t = 1e-8)]
    ridge: f64,
    /// Where to write the reproduced trajectory (same layout as the demo).
    #[arg(long)]
    out: PathBuf,
}

fn read_csv(path: &PathBuf) -> Result<(Option<csv::StringRecord>, Vec<Vec<f64>>)> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    let mut header = None;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: cannot read row {}", path.display(), i + 1))?;
        if rec.iter().all(|f| f.is_empty()) {
            continue;
        }
        if i == 0 && rec.get(0).is_some_and(|f| f.parse::<f64>().is_err()) {
            header = Some(rec);
            continue;
        }
        let row = rec
            .iter()
            .enumerate()
            .map(|(j, f)| {
                let v: f64 = f.parse().with_context(|| {
                    format!(
                        "{}: row {}, column {}: `{f}` is not a number",
                        path.display(),
                        i + 1,
                        j + 1
                    )
                })?;
                anyhow::ensure!(
                    v.is_finite(),
                    "{}: row {}, column {}: non-finite value",
                    path.display(),
                    i + 1,
                    j + 1
                );
                Ok(v)
            })
            .collect::<Result<Vec<f64>>>()?;
        if let Some(first) = rows.first() {
            if row.len() != first.len() {
                bail!(
                    "{}: ragged CSV: row {} has {} columns, earlier rows have {}",
                    path.display(),
                    i + 1,
                    row.len(),
                    first.len()
                );
            }
        }
        rows.push(row);
    }
    if rows.len() < 2 {
        bail!(
            "{}: need at least 2 data rows, found {}",
            path.display(),
            rows.len()
        );
    }
    Ok((header, rows))
}

fn main() -> Result<()> {
    let a = Args::parse();
    let (header, rows) = read_csv(&a.demo)?;
    let (t, d) = (rows.len(), rows[0].len());
    let dev = Device::Cpu;
    let cfg = DmpConfig::new(d, a.basis, t, a.dt);
    let dmp = Dmp::new(cfg, &dev, DType::F64)?;
    let demo = Tensor::from_vec(rows.concat(), (1, t, d), &dev)?;
    let params = dmp.fit(&demo, a.ridge)?;
    let y = dmp.rollout(&params)?.squeeze(0)?.to_vec2::<f64>()?;
    let tmp = a.out.with_extension("csv.tmp");
    {
        let mut w = csv::Writer::from_path(&tmp)
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        if let Some(h) = header {
            w.write_record(&h)?;
        }
        for row in &y {
            w.write_record(row.iter().map(|v| format!("{v:.9}")))?;
        }
        w.flush()?;
    }
    std::fs::rename(&tmp, &a.out)
        .with_context(|| format!("cannot move {} into place", tmp.display()))?;
    let err = y
        .iter()
        .flatten()
        .zip(rows.iter().flatten())
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    eprintln!(
        "fitted {t} steps × {d} DOFs with {} basis functions; max |error| = {err:.3e}; wrote {}",
        a.basis,
        a.out.display()
    );
    Ok(())
}
