//! `scenes.png` of a report: a grid of recorded episodes' scenes, each with the target
//! marked, where the cube came to rest, the bowl numbers and a caption wrapped inside its
//! panel.

use std::path::Path;

use image::{Rgb, RgbImage};
use mpn_sim::sample_scene;

use super::scene::{labelled_scene, resized, SceneMarks};
use super::text::with_caption;
use crate::plot::write_png;
use crate::records::{EpisodeRecord, EvalReport};
use crate::Result;

/// Scene panels in `scenes.png`.
const SCENE_PANELS: usize = 4;
/// Panels per row.
const COLUMNS: usize = 2;
/// Image size of one panel, pixels.
const PANEL_PX: u32 = 300;
/// Caption text size, pixels.
const CAPTION_PX: f32 = 12.0;
/// Most lines per caption paragraph.
const CAPTION_LINES: usize = 4;
/// White space between and around panels, pixels.
const GAP: u32 = 10;

/// What happened in a recorded episode, in words.
pub(crate) fn outcome_text(e: &EpisodeRecord) -> String {
    let err = e
        .target_error_cm
        .map(|v| format!(", {v:.1} cm from the target centre"))
        .unwrap_or_default();
    if e.success {
        format!("success{err}")
    } else {
        format!(
            "{}{err}",
            e.failure.as_deref().unwrap_or("failure").replace('_', " ")
        )
    }
}

/// The recorded episodes shown in `scenes.png`: the first failure of each condition, then
/// the first episodes of each condition, up to [`SCENE_PANELS`].
fn pick_panels(r: &EvalReport) -> Vec<&EpisodeRecord> {
    let mut out: Vec<&EpisodeRecord> = Vec::new();
    for pass in 0..2 {
        for (c, _) in &r.conditions.0 {
            if out.len() == SCENE_PANELS {
                return out;
            }
            let pick = r
                .episodes
                .iter()
                .find(|e| e.condition == *c && (pass == 1 || !e.success) && !out.contains(e));
            if let Some(e) = pick {
                out.push(e);
            }
        }
    }
    for e in &r.episodes {
        if out.len() == SCENE_PANELS {
            break;
        }
        if !out.contains(&e) {
            out.push(e);
        }
    }
    out
}

/// Writes `scenes.png` (re-sampling the scenes of a few recorded episodes) and returns the
/// episodes it shows, in panel order.
pub(crate) fn scene_panels<'a>(r: &'a EvalReport, path: &Path) -> Result<Vec<&'a EpisodeRecord>> {
    let panels = pick_panels(r);
    let cam = resized(&r.camera, PANEL_PX);
    let mut images = Vec::with_capacity(panels.len());
    for e in &panels {
        let scene = sample_scene(e.scene_seed, &e.condition.scene_spec())?;
        let marks = SceneMarks {
            target: Some(e.target),
            landing: e.landing,
        };
        let caption = [
            format!("{} #{}: \"{}\"", e.condition, e.index, e.sentence),
            outcome_text(e),
        ];
        let img = labelled_scene(&scene, &cam, &marks);
        images.push(with_caption(
            &img,
            &caption,
            CAPTION_PX,
            PANEL_PX,
            CAPTION_LINES,
        ));
    }
    let cols = panels.len().clamp(1, COLUMNS) as u32;
    let rows = panels.len().div_ceil(COLUMNS).max(1) as u32;
    let cell_h = images.iter().map(|i| i.height()).max().unwrap_or(PANEL_PX);
    let mut grid = RgbImage::from_pixel(
        cols * (PANEL_PX + GAP) + GAP,
        rows * (cell_h + GAP) + GAP,
        Rgb([255; 3]),
    );
    for (k, img) in images.iter().enumerate() {
        let (c, r) = ((k % COLUMNS) as u32, (k / COLUMNS) as u32);
        let (x, y) = (GAP + c * (PANEL_PX + GAP), GAP + r * (cell_h + GAP));
        image::imageops::replace(&mut grid, img, x.into(), y.into());
    }
    write_png(path, &grid)?;
    Ok(panels)
}
