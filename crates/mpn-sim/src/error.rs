//! The crate's single error type.

use std::path::PathBuf;

/// Everything that can go wrong in `mpn-sim`.
///
/// Executing a trajectory never returns this type: a bad trajectory is an episode
/// that fails (see [`crate::Failure`]), not an error. Stepping a [`crate::World`] with a bad
/// target is an error.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A URDF file could not be read from disk (missing, unreadable, not UTF-8).
    #[error("cannot read URDF file `{}`: {source}", file.display())]
    UrdfIo {
        /// The file that was asked for.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The URDF text is not well-formed XML or does not deserialize into a `<robot>`.
    #[error("malformed URDF `{file}`: {element}: {message}")]
    UrdfParse {
        /// The file (or `"<embedded ur5.urdf>"` for the built-in robot).
        file: String,
        /// The first element that does not parse on its own, e.g. ``joint `elbow_joint` ``
        /// (`<robot>` when the document structure itself is broken).
        element: String,
        /// The parser's message.
        message: String,
    },
    /// The URDF parsed but one of its elements does not describe a robot this crate can use
    /// (a dangling link reference, a non-finite number, a wrong number of revolute joints, …).
    #[error("invalid URDF `{file}`: {element}: {message}")]
    UrdfElement {
        /// The file (or `"<embedded ur5.urdf>"` for the built-in robot).
        file: String,
        /// The offending element, e.g. ``joint `elbow_joint` ``.
        element: String,
        /// What is wrong with it.
        message: String,
    },
    /// Inverse kinematics did not reach the target within tolerance.
    #[error(
        "inverse kinematics failed{}: position error {position_error_m:.2e} m, orientation error {orientation_error_rad:.2e} rad",
        if context.is_empty() { String::new() } else { format!(" ({context})") }
    )]
    IkFailed {
        /// What the target was for (e.g. `"above target bowl"`); empty for a plain call.
        context: String,
        /// Remaining TCP position error of the best solution found, metres.
        position_error_m: f64,
        /// Remaining TCP orientation error of the best solution found, radians.
        orientation_error_rad: f64,
    },
    /// An argument is outside what the function accepts (non-finite target, empty range, …).
    #[error("invalid argument `{what}`: {message}")]
    InvalidArgument {
        /// The argument's name.
        what: &'static str,
        /// Why it is rejected.
        message: String,
    },
    /// The scene sampler could not satisfy the spec within its attempt budget.
    #[error("could not sample a scene for seed {seed} after {attempts} attempts: {reason}")]
    SceneSampling {
        /// The seed that was asked for.
        seed: u64,
        /// How many full placement attempts were made.
        attempts: usize,
        /// The constraint that kept failing.
        reason: String,
    },
    /// The demonstrator produced joint solutions that jump between IK branches (a wrist or
    /// elbow flip), which would make the demonstration discontinuous.
    #[error(
        "demonstration is discontinuous at {waypoint}: joint {joint} jumps by {jump_rad:.3} rad"
    )]
    Discontinuous {
        /// The waypoint whose solution jumped.
        waypoint: String,
        /// The joint index (0-based).
        joint: usize,
        /// The size of the jump, radians.
        jump_rad: f64,
    },
    /// No attempt of [`crate::first_solvable_scene`] gave a scene that could be sampled and
    /// demonstrated.
    #[error("no solvable scene in {attempts} attempts (last error: {last})")]
    NoSolvableScene {
        /// How many scenes were tried ([`crate::MAX_SCENE_ATTEMPTS`]).
        attempts: u32,
        /// Why the last attempt was rejected (an error for which [`SimError::is_resample`]
        /// holds).
        last: Box<SimError>,
    },
    /// [`crate::World::step`] was called when the episode takes no more steps.
    #[error("the episode takes no more steps after {steps}: {reason}")]
    EpisodeOver {
        /// Steps taken so far.
        steps: usize,
        /// Why: the outcome is decided, or the step limit is reached.
        reason: &'static str,
    },
    /// Writing an image failed.
    #[error("cannot write image `{}`: {message}", file.display())]
    Image {
        /// The file that was being written.
        file: PathBuf,
        /// The encoder's or file system's message.
        message: String,
    },
}

impl SimError {
    /// Whether this error rejects one sampled scene rather than the request: the scene could
    /// not be placed ([`SimError::SceneSampling`]) or the scripted demonstrator cannot solve
    /// it ([`SimError::IkFailed`], [`SimError::Discontinuous`]). Retry loops draw the next
    /// scene on these ([`crate::first_solvable_scene`]) and give up on anything else.
    pub fn is_resample(&self) -> bool {
        matches!(
            self,
            SimError::SceneSampling { .. }
                | SimError::IkFailed { .. }
                | SimError::Discontinuous { .. }
        )
    }
}
