//! The rollout animation: the physics world stepped along a trajectory and rendered from
//! the scene camera (the view of `scene.png`), with bowl numbers, the target marker, the
//! time and a caption (command and outcome) on every frame.

use std::path::Path;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, RgbImage};
use mpn_sim::{draw_marker, project, CameraConfig, Marker, Phase, Robot, Scene, World, CUBE_EDGE};

use super::scene::{label_bowls, label_px, mark_scene, pixel_radius, SceneMarks, CAPTION_LINES};
use super::text::{draw_text, fill_rect, line_height, text_width, with_caption};
use crate::{EvalError, Result};

/// Frames of [`rollout_gif`].
pub const GIF_FRAMES: usize = 40;

/// Longest the arm holds its last sample after the trajectory while the cube settles,
/// seconds (the physics' own settle limit is longer; the animation need not be).
const SETTLE_HOLD_S: f64 = 3.0;
/// How long the last frame stays up before the loop restarts, milliseconds.
const LAST_FRAME_MS: u32 = 1500;
/// Caption text size of the animation, pixels.
const CAPTION_PX: f32 = 13.0;

/// Steps `world` along `trajectory`, then holds its last sample while the released cube
/// settles (at most [`SETTLE_HOLD_S`]), calling `at_step` after every step; stops at the
/// first step the world refuses (an invalid sample, the outcome decided). Returns the
/// steps taken.
fn play(
    world: &mut World,
    trajectory: &[[f32; 7]],
    mut at_step: impl FnMut(&World, usize),
) -> usize {
    let hold = (SETTLE_HOLD_S / world.dt()).ceil() as usize;
    let last = trajectory.last().copied().unwrap_or([0.0; 7]);
    let rows = trajectory.iter().chain(std::iter::repeat_n(&last, hold));
    let mut steps = 0;
    for (k, row) in rows.enumerate() {
        if k >= trajectory.len() && world.phase() != Phase::Released {
            break;
        }
        match world.step(&row.map(f64::from)) {
            Ok(phase) => {
                steps += 1;
                at_step(world, steps);
                if phase.is_ended() {
                    break;
                }
            }
            Err(_) => break,
        }
    }
    steps
}

/// Rings the cube in its own colour between dark outlines: seen from above, the arm hides
/// the cube it holds and often the cube it has just dropped.
fn mark_cube(img: &mut RgbImage, world: &World, camera: &CameraConfig) {
    let c: [f64; 3] = world.cube_pose().translation.vector.into();
    let (Some(at), Some(r)) = (
        project(camera, c),
        pixel_radius(camera, c, CUBE_EDGE * 0.75),
    ) else {
        return;
    };
    for (d, rgb) in [
        (-1.0, [60, 30, 0]),
        (0.0, [240, 150, 40]),
        (0.5, [240, 150, 40]),
        (1.5, [60, 30, 0]),
    ] {
        draw_marker(img, at, Marker::Ring, r + 1.0 + d, rgb);
    }
}

/// One frame: the world seen by `camera` with the marks, the cube ringed, bowl numbers
/// and the time.
fn frame(world: &World, camera: &CameraConfig, marks: &SceneMarks, t: f64) -> RgbImage {
    let mut img = world.render(camera);
    mark_scene(&mut img, world.scene(), camera, marks);
    mark_cube(&mut img, world, camera);
    label_bowls(&mut img, world.scene(), camera, label_px(camera.width));
    let px = label_px(camera.width);
    let text = format!("t = {t:.1} s");
    let (w, h) = (text_width(&text, px), line_height(px));
    fill_rect(
        &mut img,
        (4, 4),
        ((w + 14.0) as i32, (h + 8.0) as i32),
        [255, 255, 255],
        0.85,
    );
    draw_text(&mut img, &text, (9.0, 8.0), px, [0, 0, 0]);
    img
}

/// Writes an animated GIF (the name must end in `.gif`; looping, [`GIF_FRAMES`] frames)
/// of the arm following `trajectory` (period `dt`) in `scene`, seen by `camera` (the
/// scene camera at, e.g., 384 px: the view of [`super::scene_figure`]). Each frame is
/// [`mpn_sim::World::render`] of the stepped world — the arm's collision shapes and the
/// cube where physics has them — with `marks.target` ringed, the bowl numbers, the time
/// and `caption` (e.g. the command and the outcome) below; the last frame adds
/// `marks.landing` and stays up longer. After the trajectory the arm holds its last
/// sample while the cube settles; a sample the world refuses freezes the animation there.
#[allow(clippy::too_many_arguments)]
pub fn rollout_gif(
    path: &Path,
    robot: &Robot,
    scene: &Scene,
    camera: &CameraConfig,
    trajectory: &[[f32; 7]],
    dt: f64,
    marks: &SceneMarks,
    caption: &[String],
) -> Result<()> {
    crate::plot::check_extension(path, "gif")?;
    super::check_trajectory(trajectory, dt, "animate")?;
    // A first run finds the length, a second renders evenly spaced frames of it (the
    // world is deterministic, so both runs see the same states).
    let steps = play(&mut World::new(robot, scene, dt)?, trajectory, |_, _| {});
    let at: Vec<usize> = (0..GIF_FRAMES)
        .map(|k| (k * steps + (GIF_FRAMES - 1) / 2) / (GIF_FRAMES - 1))
        .collect();
    let during = SceneMarks {
        target: marks.target,
        landing: None,
    };
    let mut images = Vec::with_capacity(GIF_FRAMES);
    let mut world = World::new(robot, scene, dt)?;
    let mut grab = |world: &World, step: usize| {
        let t = step.saturating_sub(1) as f64 * dt;
        while images.len() < GIF_FRAMES && at[images.len()] == step {
            let m = if images.len() + 1 == GIF_FRAMES {
                marks
            } else {
                &during
            };
            images.push(frame(world, camera, m, t));
        }
    };
    grab(&world, 0);
    play(&mut world, trajectory, &mut grab);
    while images.len() < GIF_FRAMES {
        images.push(frame(
            &world,
            camera,
            marks,
            steps.saturating_sub(1) as f64 * dt,
        ));
    }
    let step_ms = (steps as f64 * dt / (GIF_FRAMES - 1) as f64 * 1000.0)
        .round()
        .clamp(40.0, 500.0) as u32;
    let frames = images.iter().enumerate().map(|(k, img)| {
        let rgba = image::DynamicImage::ImageRgb8(with_caption(
            img,
            caption,
            CAPTION_PX,
            0,
            CAPTION_LINES,
        ))
        .into_rgba8();
        let ms = if k + 1 == GIF_FRAMES {
            LAST_FRAME_MS
        } else {
            step_ms
        };
        Frame::from_parts(rgba, 0, 0, Delay::from_numer_denom_ms(ms, 1))
    });
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 10);
        let io = |e: image::ImageError| EvalError::io(path, std::io::Error::other(e.to_string()));
        enc.set_repeat(Repeat::Infinite).map_err(io)?;
        enc.encode_frames(frames).map_err(io)?;
    }
    Ok(mpn_data::atomic::write_atomic(path, &bytes)?)
}
