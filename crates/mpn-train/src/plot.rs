//! PNG plots (plotters into an RGB buffer, encoded with `image`): loss curves now, report
//! figures as they land. Text uses the DejaVu Sans font shipped in `assets/fonts`, so no
//! system fonts or C libraries are needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::train::read_metrics;
use crate::{Result, TrainError};

static FONT: Once = Once::new();

/// Registers the bundled font for plotters' `sans-serif` family (once per process).
fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
        // A failure only loses text on plots; the plot itself is still drawn.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Draws with `draw` on a `w × h` canvas and writes a PNG atomically.
pub fn render_png(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(
        DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    ) -> std::result::Result<(), String>,
) -> Result<()> {
    register_font();
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
        draw(root.clone()).map_err(|e| plot_error(path, e))?;
        root.present().map_err(|e| plot_error(path, e))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| plot_error(path, "bad buffer"))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| plot_error(path, e))?;
    crate::atomic::write_atomic(path, &png)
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
    render_png(out, (800, 500), |root| {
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
                (|e: &crate::train::EpochMetrics| e.train_loss) as fn(&_) -> f64,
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
    })
}
