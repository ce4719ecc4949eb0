//! Drawing scenes until the scripted demonstrator solves one: the single retry rule that
//! dataset generation and evaluation share, so both draw from the same distribution.

use crate::{demonstrate, DemoConfig, Demonstration, Robot, Scene, SimError};

/// Most scenes [`first_solvable_scene`] tries before it gives up.
pub const MAX_SCENE_ATTEMPTS: u32 = 64;

/// A scene the scripted demonstrator solved, as found by [`first_solvable_scene`].
#[derive(Clone, Debug, PartialEq)]
pub struct SolvedScene<T> {
    /// The scene (its `seed` is the seed of the attempt that worked).
    pub scene: Scene,
    /// What the sampler returned besides the scene (e.g. the absent kind of
    /// [`crate::sample_invalid_scene`]; `()` for [`crate::sample_scene`]).
    pub extra: T,
    /// The scripted demonstration of `scene`.
    pub demo: Demonstration,
    /// Attempts rejected before this one (= the index of the attempt that worked).
    pub resampled: u32,
}

/// The first scene, over attempts `k = 0, 1, …, MAX_SCENE_ATTEMPTS − 1`, that
/// `sample(seed_of_attempt(k))` produces and that [`demonstrate`]`(robot, scene, demo)`
/// solves.
///
/// An attempt is rejected, and the next one tried, when sampling or the demonstration fails
/// with an error for which [`SimError::is_resample`] holds (a scene that cannot be placed,
/// IK that does not reach a waypoint, a discontinuous demonstration); any other error is
/// returned at once. When every attempt is rejected the error is
/// [`SimError::NoSolvableScene`] with the last rejection. Deterministic when `sample` is:
/// seeds are drawn in attempt order, once each.
pub fn first_solvable_scene<T>(
    robot: &Robot,
    demo: &DemoConfig,
    seed_of_attempt: impl Fn(u32) -> u64,
    mut sample: impl FnMut(u64) -> Result<(Scene, T), SimError>,
) -> Result<SolvedScene<T>, SimError> {
    let mut attempt = 0;
    loop {
        let tried = sample(seed_of_attempt(attempt)).and_then(|(scene, extra)| {
            let d = demonstrate(robot, &scene, demo)?;
            Ok((scene, extra, d))
        });
        let rejection = match tried {
            Ok((scene, extra, demo)) => {
                return Ok(SolvedScene {
                    scene,
                    extra,
                    demo,
                    resampled: attempt,
                })
            }
            Err(e) if e.is_resample() => e,
            Err(e) => return Err(e),
        };
        attempt += 1;
        if attempt == MAX_SCENE_ATTEMPTS {
            return Err(SimError::NoSolvableScene {
                attempts: attempt,
                last: Box::new(rejection),
            });
        }
    }
}
