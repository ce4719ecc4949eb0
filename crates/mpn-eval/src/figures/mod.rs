//! Figures of single episodes: an annotated scene ([`scene_figure`]), the 7 channels of a
//! trajectory ([`trajectory_figure`]), an animation of the rollout from the scene camera
//! ([`rollout_gif`]), and the animations of an evaluation's failed episodes
//! ([`failure_gifs`]).
//!
//! Text is laid out with the shipped font (`text`), so captions wrap inside their image
//! with the font's own spacing. Every figure is a pure function of its inputs: the same
//! scene, trajectory and caption give the same bytes.

mod failures;
mod panels;
mod rollout;
mod scene;
pub(crate) mod text;
mod trajectory;

pub use failures::{failure_gifs, FailureGif, FailureGifOptions, FAILURES_DIR};
pub(crate) use panels::{outcome_text, scene_panels};
pub use rollout::{rollout_gif, GIF_FRAMES};
pub use scene::{annotated_scene, resized, scene_figure, SceneMarks};
pub use trajectory::trajectory_figure;

/// Refuses a trajectory with no samples or a sample period that is not a positive number:
/// there is nothing to `verb` ("plot", "animate").
pub(crate) fn check_trajectory(trajectory: &[[f32; 7]], dt: f64, verb: &str) -> crate::Result<()> {
    if trajectory.is_empty() || !(dt.is_finite() && dt > 0.0) {
        return Err(crate::EvalError::InvalidArgument {
            what: "trajectory",
            message: format!(
                "{} samples with dt = {dt}: nothing to {verb}",
                trajectory.len()
            ),
        });
    }
    Ok(())
}
