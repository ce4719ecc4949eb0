//! `metrics.jsonl` (one JSON line per epoch, rewritten atomically) and the loss curve
//! drawn from it.

use std::path::Path;

use mpn_eval::plot::render_png;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Result, TrainError};

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EpochMetrics {
    /// 1-based epoch.
    pub epoch: usize,
    /// Optimizer steps so far.
    pub step: u64,
    /// Mean training loss over the epoch.
    pub train_loss: f64,
    /// Mean training trajectory MSE.
    pub train_trajectory: f64,
    /// Mean outlier-exposure hinge (0 when off).
    #[serde(default)]
    pub train_invalid: f64,
    /// Mean landing term, cm² (0 when off).
    #[serde(default)]
    pub train_landing_cm2: f64,
    /// Mean release term, cm² (0 when off).
    #[serde(default)]
    pub train_release_cm2: f64,
    /// Validation loss (dropout off).
    pub val_loss: f64,
    /// Validation trajectory MSE.
    pub val_trajectory: f64,
    /// Validation goal MSE.
    pub val_goal: f64,
    /// Learning rate at the end of the epoch.
    pub lr: f64,
    /// Training throughput.
    pub samples_per_s: f64,
    /// Wall time of the epoch, seconds.
    pub wall_s: f64,
}

pub(crate) fn append_metrics(path: &Path, m: &EpochMetrics) -> Result<()> {
    // Rewrite the whole (small) file atomically: an appended line can never be half there.
    let mut text = std::fs::read_to_string(path).unwrap_or_default();
    let line =
        serde_json::to_string(m).map_err(|e| TrainError::format(path, "-", e.to_string()))?;
    text.push_str(&line);
    text.push('\n');
    Ok(mpn_data::atomic::write_atomic(path, text.as_bytes())?)
}

pub(crate) fn truncate_metrics(path: &Path, epochs: usize) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| serde_json::from_str::<EpochMetrics>(l).is_ok_and(|m| m.epoch <= epochs))
        .collect();
    let mut out = kept.join("\n");
    if !out.is_empty() {
        out.push('\n');
    }
    Ok(mpn_data::atomic::write_atomic(path, out.as_bytes())?)
}

/// Reads `metrics.jsonl`.
pub fn read_metrics(path: &Path) -> Result<Vec<EpochMetrics>> {
    let text = std::fs::read_to_string(path).map_err(|e| TrainError::io(path, e))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| TrainError::format(path, format!("line {}", i + 1), e.to_string()))
        })
        .collect()
}

/// Training and validation loss per epoch (log scale) from `metrics.jsonl`.
pub fn loss_curve(metrics: &Path, out: &Path) -> Result<()> {
    let m = read_metrics(metrics)?;
    if m.is_empty() {
        return Ok(());
    }
    let ys = m
        .iter()
        .flat_map(|e| [e.train_loss, e.val_loss])
        .filter(|v| v.is_finite() && *v > 0.0);
    let (lo, hi) = ys.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = if lo.is_finite() {
        (lo * 0.8, hi * 1.25)
    } else {
        (1e-4, 1.0)
    };
    let last = m.last().map(|e| e.epoch).unwrap_or(1).max(2);
    Ok(render_png(out, (800, 500), |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption("MPN training loss", ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(1usize..last, (lo..hi).log_scale())
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("epoch")
            .y_desc("loss")
            .draw()
            .map_err(|e| e.to_string())?;
        for (name, color, get) in [
            (
                "train",
                BLUE,
                (|e: &EpochMetrics| e.train_loss) as fn(&_) -> f64,
            ),
            ("validation", RED, |e| e.val_loss),
        ] {
            chart
                .draw_series(LineSeries::new(
                    m.iter().map(|e| (e.epoch, get(e))),
                    color.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()
            .map_err(|e| e.to_string())?;
        Ok(())
    })?)
}
