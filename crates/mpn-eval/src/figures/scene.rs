//! The annotated scene: the rendered table with a target marker that shows on any bowl
//! colour, a landing cross, bowl numbers, and a caption wrapped below the image.

use std::path::Path;

use image::RgbImage;
use mpn_sim::{draw_marker, mark_point, project, render, CameraConfig, Marker, Scene, Shape};

use super::text::{draw_text, fill_rect, line_height, text_width, with_caption};
use crate::plot::write_png;
use crate::Result;

/// Caption text size of [`scene_figure`], pixels.
pub(crate) const CAPTION_PX: f32 = 14.0;
/// Most lines one caption paragraph wraps to (a longer one ends in "…").
pub(crate) const CAPTION_LINES: usize = 12;

/// What to mark on a scene image.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneMarks {
    /// Bowl to ring (the target or intended bowl).
    pub target: Option<usize>,
    /// Where the cube came to rest (a black cross).
    pub landing: Option<[f64; 3]>,
}

/// `camera` with its image resized to `size` × `size` (same view).
pub fn resized(camera: &CameraConfig, size: u32) -> CameraConfig {
    CameraConfig {
        width: size,
        height: size,
        ..camera.clone()
    }
}

/// Pixel radius of a circle of `r` metres around `c` as `camera` sees it (at `c`'s depth).
pub(crate) fn pixel_radius(camera: &CameraConfig, c: [f64; 3], r: f64) -> Option<f32> {
    let a = project(camera, c)?;
    let b = project(camera, [c[0] + r, c[1], c[2]])
        .or_else(|| project(camera, [c[0] - r, c[1], c[2]]))?;
    Some(((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt())
}

/// Rings bowl `index` with a white band between two black outlines just outside its rim:
/// white shows on dark bowls, black on light ones, so the mark reads on every bowl colour.
pub(crate) fn mark_target(img: &mut RgbImage, scene: &Scene, camera: &CameraConfig, index: usize) {
    let Some(b) = scene.bowls.get(index) else {
        return;
    };
    let c = [b.x, b.y, b.height()];
    // Around a square's corners, not across them.
    let reach = match b.kind.shape {
        Shape::Round => b.edge() / 2.0,
        Shape::Square => b.edge() / 2.0 * std::f64::consts::SQRT_2,
    };
    let (Some(at), Some(r)) = (project(camera, c), pixel_radius(camera, c, reach)) else {
        return;
    };
    let band = (camera.width as f32 / 160.0).clamp(1.0, 3.0);
    let r = r + 2.0 + band;
    let mut d = -band - 1.0;
    while d <= band + 1.0 {
        let rgb = if d.abs() > band {
            [0, 0, 0]
        } else {
            [255, 255, 255]
        };
        draw_marker(img, at, Marker::Ring, r + d, rgb);
        d += 0.5;
    }
}

/// The rendered scene with the target marked and a cross at the landing point.
pub fn annotated_scene(scene: &Scene, camera: &CameraConfig, marks: &SceneMarks) -> RgbImage {
    let mut img = render(scene, camera);
    mark_scene(&mut img, scene, camera, marks);
    img
}

/// Draws `marks` onto an image of `scene` taken with `camera`.
pub(crate) fn mark_scene(
    img: &mut RgbImage,
    scene: &Scene,
    camera: &CameraConfig,
    marks: &SceneMarks,
) {
    if let Some(t) = marks.target {
        mark_target(img, scene, camera, t);
    }
    if let Some(p) = marks.landing {
        let s = (camera.width as f32 / 40.0).max(3.0);
        for d in [-0.6, 0.0, 0.6] {
            mark_point(img, camera, p, Marker::Cross, s + 1.5 + d, [255, 255, 255]);
        }
        mark_point(img, camera, p, Marker::Cross, s, [0, 0, 0]);
    }
}

/// Font size of the bowl numbers on an image `width` pixels wide.
pub(crate) fn label_px(width: u32) -> f32 {
    (width as f32 / 26.0).clamp(10.0, 20.0)
}

/// Writes each bowl's index in a white box at its rim towards the image's top left (image
/// up = +x, right = −y for the default camera), so it hides no landing mark at the centre.
pub(crate) fn label_bowls(img: &mut RgbImage, scene: &Scene, camera: &CameraConfig, px: f32) {
    for (i, b) in scene.bowls.iter().enumerate() {
        let r = b.edge() / 2.0 * 0.72;
        let Some((u, v)) = project(camera, [b.x + r, b.y + r, b.height()]) else {
            continue;
        };
        let text = i.to_string();
        let (w, h) = (text_width(&text, px), line_height(px));
        let (x0, y0) = (u - w / 2.0 - 3.0, v - h / 2.0);
        let corner = |x: f32, y: f32| (x.round() as i32, y.round() as i32);
        fill_rect(
            img,
            corner(x0 - 1.0, y0 - 1.0),
            corner(x0 + w + 7.0, y0 + h + 1.0),
            [0, 0, 0],
            0.6,
        );
        fill_rect(
            img,
            corner(x0, y0),
            corner(x0 + w + 6.0, y0 + h),
            [255, 255, 255],
            0.9,
        );
        draw_text(img, &text, (x0 + 3.0, y0), px, [0, 0, 0]);
    }
}

/// The annotated scene with bowl numbers, as `scene_figure` and the report panels show it.
pub(crate) fn labelled_scene(scene: &Scene, camera: &CameraConfig, marks: &SceneMarks) -> RgbImage {
    let mut img = annotated_scene(scene, camera, marks);
    label_bowls(&mut img, scene, camera, label_px(camera.width));
    img
}

/// Writes a PNG (the name must end in `.png`) of the scene rendered with `camera` (use a
/// large one, e.g. 384 px), the marks, the bowl indices, and the `caption` lines wrapped
/// to the image width below it.
pub fn scene_figure(
    path: &Path,
    scene: &Scene,
    camera: &CameraConfig,
    marks: &SceneMarks,
    caption: &[String],
) -> Result<()> {
    crate::plot::check_extension(path, "png")?;
    let img = labelled_scene(scene, camera, marks);
    write_png(
        path,
        &with_caption(&img, caption, CAPTION_PX, 200, CAPTION_LINES),
    )
}
