//! Figures of single episodes: an annotated scene, the 7 channels of a trajectory, and an
//! animated GIF of the arm (a projected link chain) and the cube.

use std::path::Path;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, Rgb, RgbImage, RgbaImage};
use mpn_sim::{
    draw_marker, mark_point, project, render, CameraConfig, Marker, Outcome, Robot, Scene,
    CUBE_EDGE, GRAVITY, RELEASE_THRESHOLD,
};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use mpn_data::schema::DOF_NAMES;

use crate::plot::render_png;
use crate::{EvalError, Result};

/// Frames of [`rollout_gif`].
pub const GIF_FRAMES: usize = 40;

/// Colour of the target ring.
const TARGET_RGB: [u8; 3] = [20, 200, 20];
/// Colour of the landing cross.
const LANDING_RGB: [u8; 3] = [0, 0, 0];
/// Colour of the cube in animations.
const CUBE_RGB: [u8; 3] = [230, 120, 20];
/// Line colours of the six joints in trajectory plots.
const JOINT_RGB: [(u8, u8, u8); 6] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (23, 190, 207),
];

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

/// The rendered scene with a ring around the target bowl and a cross at the landing point.
pub fn annotated_scene(scene: &Scene, camera: &CameraConfig, marks: &SceneMarks) -> RgbImage {
    let mut img = render(scene, camera);
    let ppm = mpn_sim::pixels_per_metre(camera).unwrap_or(100.0) as f32;
    if let Some(b) = marks.target.and_then(|t| scene.bowls.get(t)) {
        let r = (b.edge() as f32 / 2.0 * ppm + 3.0).max(4.0);
        let c = [b.x, b.y, b.height()];
        mark_point(&mut img, camera, c, Marker::Ring, r, TARGET_RGB);
        mark_point(&mut img, camera, c, Marker::Ring, r + 1.0, TARGET_RGB);
    }
    if let Some(p) = marks.landing {
        let s = (camera.width as f32 / 40.0).max(3.0);
        mark_point(&mut img, camera, p, Marker::Cross, s + 1.0, [255, 255, 255]);
        mark_point(&mut img, camera, p, Marker::Cross, s, LANDING_RGB);
    }
    img
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Copies `img` onto `area` with its top-left corner at `(x0, y0)`.
pub(crate) fn blit(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    img: &RgbImage,
    (x0, y0): (i32, i32),
) -> std::result::Result<(), String> {
    for (x, y, p) in img.enumerate_pixels() {
        area.draw_pixel(
            (x0 + x as i32, y0 + y as i32),
            &RGBColor(p.0[0], p.0[1], p.0[2]),
        )
        .map_err(err)?;
    }
    Ok(())
}

/// Writes bowl index labels at the projected bowl centres of an image blitted at `origin`.
pub(crate) fn label_bowls(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    scene: &Scene,
    camera: &CameraConfig,
    origin: (i32, i32),
    font_px: u32,
) -> std::result::Result<(), String> {
    let style = TextStyle::from(("sans-serif", font_px).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    for (i, b) in scene.bowls.iter().enumerate() {
        // At the rim towards the image's top left (image up = +x, right = −y for the
        // default camera), so the label does not hide a landing mark at the centre.
        let r = b.edge() / 2.0 * 0.72;
        let Some((u, v)) = project(camera, [b.x + r, b.y + r, b.height()]) else {
            continue;
        };
        let (x, y) = (origin.0 + u as i32, origin.1 + v as i32);
        let h = font_px as i32 / 2 + 2;
        area.draw(&Rectangle::new(
            [(x - h, y - h), (x + h, y + h)],
            WHITE.mix(0.85).filled(),
        ))
        .map_err(err)?;
        area.draw(&Text::new(i.to_string(), (x, y), style.clone()))
            .map_err(err)?;
    }
    Ok(())
}

/// Writes a PNG of the scene rendered with `camera` (use a large one, e.g. 384 px), the
/// marks, the bowl indices at the bowl centres, and `caption` lines below the image.
pub fn scene_figure(
    path: &Path,
    scene: &Scene,
    camera: &CameraConfig,
    marks: &SceneMarks,
    caption: &[String],
) -> Result<()> {
    let img = annotated_scene(scene, camera, marks);
    let (w, h) = (img.width(), img.height());
    let line = 18;
    let total_h = h + 8 + line * caption.len() as u32;
    // ~7.5 px per character at 14 px.
    let text_w = caption
        .iter()
        .map(|c| c.chars().count() as u32 * 15 / 2 + 12)
        .max()
        .unwrap_or(0);
    render_png(path, (w.max(200).max(text_w.min(2000)), total_h), |root| {
        blit(&root, &img, (0, 0))?;
        label_bowls(&root, scene, camera, (0, 0), (w / 28).clamp(10, 20))?;
        let style = TextStyle::from(("sans-serif", 14).into_font()).color(&BLACK);
        for (k, text) in caption.iter().enumerate() {
            root.draw(&Text::new(
                text.clone(),
                (6, (h + 4 + line * k as u32) as i32),
                style.clone(),
            ))
            .map_err(err)?;
        }
        Ok(())
    })
}

/// Writes a plot of the 7 channels of `trajectory` over time: the six joints (radians,
/// with the goal as dotted lines when given) above, the gripper (1 closed … 0 open, with
/// the release threshold) below.
pub fn trajectory_figure(
    path: &Path,
    trajectory: &[[f32; 7]],
    dt: f64,
    goal: Option<[f32; 7]>,
    title: &str,
) -> Result<()> {
    if trajectory.is_empty() || !(dt.is_finite() && dt > 0.0) {
        return Err(EvalError::InvalidArgument {
            what: "trajectory",
            message: format!(
                "{} samples with dt = {dt}: nothing to plot",
                trajectory.len()
            ),
        });
    }
    let t_end = ((trajectory.len() - 1) as f64 * dt).max(dt);
    let finite = |v: f32| v.is_finite().then_some(v as f64);
    let joint_values = trajectory
        .iter()
        .flat_map(|r| r[..6].iter().copied())
        .chain(goal.iter().flat_map(|g| g[..6].iter().copied()))
        .filter_map(finite);
    let (lo, hi) = joint_values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (lo, hi) = if lo.is_finite() {
        (lo - 0.1, hi + 0.1)
    } else {
        (-1.0, 1.0)
    };
    render_png(path, (900, 620), |root| {
        let (top, bottom) = root.split_vertically(440);
        let mut chart = ChartBuilder::on(&top)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .y_desc("joint angle (rad)")
            .draw()
            .map_err(err)?;
        for j in 0..6 {
            let (r, g, b) = JOINT_RGB[j];
            let color = RGBColor(r, g, b);
            chart
                .draw_series(LineSeries::new(
                    trajectory
                        .iter()
                        .enumerate()
                        .filter_map(|(k, r)| finite(r[j]).map(|v| (k as f64 * dt, v))),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(DOF_NAMES[j])
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            if let Some(g) = goal.and_then(|g| finite(g[j])) {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(0.0, g), (t_end, g)],
                        4,
                        4,
                        color.stroke_width(1),
                    ))
                    .map_err(err)?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(err)?;
        let mut chart = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_end, -0.05..1.05)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("gripper")
            .draw()
            .map_err(err)?;
        chart
            .draw_series(DashedLineSeries::new(
                [
                    (0.0, RELEASE_THRESHOLD as f64),
                    (t_end, RELEASE_THRESHOLD as f64),
                ],
                5,
                5,
                RED.stroke_width(1),
            ))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                trajectory
                    .iter()
                    .enumerate()
                    .filter_map(|(k, r)| finite(r[6]).map(|v| (k as f64 * dt, v))),
                BLACK.stroke_width(2),
            ))
            .map_err(err)?;
        Ok(())
    })
}

/// The camera of [`rollout_gif`]: an oblique view from the front right that shows the arm
/// above the table.
pub fn gif_camera(size: u32) -> CameraConfig {
    CameraConfig {
        width: size,
        height: size,
        eye: [1.45, -1.0, 0.95],
        look_at: [0.32, 0.0, 0.2],
        up: [0.0, 0.0, 1.0],
        fov_y_deg: 33.0,
        ..CameraConfig::default()
    }
}

/// Joints and gripper of `trajectory` at time `t` (linear interpolation, held at the ends).
fn sample_at(trajectory: &[[f32; 7]], dt: f64, t: f64) -> ([f64; 6], f64) {
    let last = trajectory.len() - 1;
    let x = (t / dt).clamp(0.0, last as f64);
    let i = (x.floor() as usize).min(last);
    let j = (i + 1).min(last);
    let f = x - i as f64;
    let v = |c: usize| trajectory[i][c] as f64 * (1.0 - f) + trajectory[j][c] as f64 * f;
    (std::array::from_fn(v), v(6))
}

fn draw_segment(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), radius: f32, color: [u8; 3]) {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    if !len.is_finite() || len > 4096.0 {
        return;
    }
    let steps = (len * 2.0).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let f = s as f32 / steps as f32;
        let p = (a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f);
        draw_marker(img, p, Marker::Dot, radius, color);
    }
}

/// Draws the arm at `q` (the chain of joint-frame origins, then the TCP, and two fingers
/// opened by `gripper`) onto `img`.
fn draw_arm(img: &mut RgbImage, robot: &Robot, camera: &CameraConfig, q: &[f64; 6], gripper: f64) {
    let frames = robot.frames(q);
    let tcp = robot.fk(q);
    let mut pts: Vec<[f64; 3]> = frames.iter().map(|f| f.translation.vector.into()).collect();
    pts.push(tcp.translation.vector.into());
    let r = (camera.width as f32 / 110.0).max(1.5);
    for w in pts.windows(2) {
        if let (Some(a), Some(b)) = (project(camera, w[0]), project(camera, w[1])) {
            draw_segment(img, a, b, r, [60, 60, 70]);
        }
    }
    for p in &pts[1..pts.len() - 1] {
        if let Some(a) = project(camera, *p) {
            draw_marker(img, a, Marker::Dot, r * 1.7, [30, 30, 40]);
        }
    }
    // Fingers: along the TCP x axis, opened by the gripper channel.
    let g = if gripper.is_finite() {
        gripper.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let half = CUBE_EDGE / 2.0 + 0.005 + 0.03 * (1.0 - g);
    let rot = tcp.rotation.to_rotation_matrix();
    let x = rot.matrix().column(0).into_owned();
    let z = rot.matrix().column(2).into_owned();
    let c = tcp.translation.vector;
    for s in [-1.0, 1.0] {
        let root = c + x * (s * half) - z * 0.04;
        let tip = c + x * (s * half) + z * 0.02;
        if let (Some(a), Some(b)) = (project(camera, root.into()), project(camera, tip.into())) {
            draw_segment(img, a, b, r * 0.8, [90, 90, 100]);
        }
    }
}

fn draw_cube(img: &mut RgbImage, camera: &CameraConfig, p: [f64; 3]) {
    let (Some(a), Some(b)) = (
        project(camera, p),
        project(camera, [p[0], p[1], p[2] + CUBE_EDGE]),
    ) else {
        return;
    };
    let r = ((a.1 - b.1).abs() * 0.6).clamp(2.0, 40.0);
    draw_marker(img, a, Marker::Dot, r + 1.0, [90, 40, 0]);
    draw_marker(img, a, Marker::Dot, r, CUBE_RGB);
}

/// Writes an animated GIF (looping, [`GIF_FRAMES`] frames, `size` px, [`gif_camera`]) of
/// the arm following `trajectory` and the cube: held at the TCP until the outcome's
/// release time, then a schematic fall — ballistic in height, linear in plan — to where
/// physics says it came to rest (the cube's simulated path is not recorded). The arm is
/// the projected chain of joint origins, drawn over the rendered scene (no occlusion).
pub fn rollout_gif(
    path: &Path,
    robot: &Robot,
    scene: &Scene,
    trajectory: &[[f32; 7]],
    dt: f64,
    outcome: &Outcome,
    size: u32,
) -> Result<()> {
    if trajectory.is_empty() || !(dt.is_finite() && dt > 0.0) {
        return Err(EvalError::InvalidArgument {
            what: "trajectory",
            message: format!(
                "{} samples with dt = {dt}: nothing to animate",
                trajectory.len()
            ),
        });
    }
    let camera = gif_camera(size.clamp(32, 1024));
    let mut background = render(scene, &camera);
    if let Some(b) = scene.bowls.get(scene.target) {
        mark_point(
            &mut background,
            &camera,
            [b.x, b.y, 0.0],
            Marker::Cross,
            3.0,
            TARGET_RGB,
        );
    }
    let duration = (trajectory.len() - 1) as f64 * dt;
    let release = outcome.release_time.filter(|t| t.is_finite());
    let landing = outcome.landing;
    let end = match release {
        Some(r) => duration.max(r + 0.8).max(outcome.time_to_rest.min(r + 4.0)),
        None => duration,
    } + 0.2;
    let release_pos = release.map(|r| {
        let (q, _) = sample_at(trajectory, dt, r);
        let p = robot.fk(&q).translation.vector;
        [p.x, p.y, p.z]
    });
    let delay_ms = ((end / GIF_FRAMES as f64) * 1000.0)
        .round()
        .clamp(20.0, 1000.0) as u32;
    let mut frames = Vec::with_capacity(GIF_FRAMES);
    for k in 0..GIF_FRAMES {
        let t = end * k as f64 / (GIF_FRAMES - 1) as f64;
        let mut img = background.clone();
        let (q, g) = sample_at(trajectory, dt, t);
        let cube = match (release, release_pos) {
            (Some(r), Some(p0)) if t >= r => {
                let fall = t - r;
                let drop_h = (p0[2] - landing[2]).max(0.0);
                let t_fall = (2.0 * drop_h / GRAVITY).sqrt().max(1e-3);
                let f = (fall / t_fall).min(1.0);
                [
                    p0[0] + (landing[0] - p0[0]) * f,
                    p0[1] + (landing[1] - p0[1]) * f,
                    (p0[2] - 0.5 * GRAVITY * fall * fall).max(landing[2]),
                ]
            }
            _ => {
                let p = robot.fk(&q).translation.vector;
                [p.x, p.y, p.z]
            }
        };
        // The cube's centre is at the TCP; draw from its bottom face.
        let bottom = [cube[0], cube[1], cube[2] - CUBE_EDGE / 2.0];
        draw_cube(&mut img, &camera, bottom);
        draw_arm(&mut img, robot, &camera, &q, g);
        let rgba = RgbaImage::from_fn(img.width(), img.height(), |x, y| {
            let Rgb([r, g, b]) = *img.get_pixel(x, y);
            image::Rgba([r, g, b, 255])
        });
        frames.push(Frame::from_parts(
            rgba,
            0,
            0,
            Delay::from_numer_denom_ms(delay_ms, 1),
        ));
    }
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 10);
        let io = |e: image::ImageError| EvalError::io(path, std::io::Error::other(e.to_string()));
        enc.set_repeat(Repeat::Infinite).map_err(io)?;
        enc.encode_frames(frames).map_err(io)?;
    }
    Ok(mpn_data::atomic::write_atomic(path, &bytes)?)
}
