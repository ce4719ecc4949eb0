//! `mpn._mpn.Episode`: one binning episode for `mpn.BinningEnv` — its scene and command
//! (an evaluation scenario, a typed command on a seeded scene, or a given scene), its
//! camera images, and its execution, whole ([`mpn_sim::execute`]'s rules) or one
//! control step at a time ([`mpn_sim::World`]).

use mpn_eval::{normalize_sentence, parse_target, scenario, EvalCondition};
use mpn_sim::{
    render, sample_scene, validate_trajectory, CameraConfig, DemoConfig, Outcome, Robot, Scene,
    SceneSpec, World, MAX_BOWLS,
};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{
    array, outcome_dict, rows7, scene_from_python, shaped, start_state, to_python,
};
use crate::errors::{eval, guard, invalid, sim};

/// One episode: a scene, the command naming its target, the camera, and (once started)
/// the steppable world.
#[pyclass(module = "mpn._mpn", name = "Episode")]
pub struct PyEpisode {
    robot: Robot,
    scene: Scene,
    instruction: String,
    camera: CameraConfig,
    scene_resampled: u32,
    world: Option<World>,
    last_frame: Option<Vec<u8>>,
    outcome: Option<Outcome>,
}

fn camera(height: u32, width: u32) -> PyResult<CameraConfig> {
    if !(1..=2048).contains(&height) || !(1..=2048).contains(&width) {
        return Err(invalid(
            "image_size",
            format!("{height}×{width} is outside 1..=2048"),
        ));
    }
    Ok(CameraConfig {
        width,
        height,
        ..CameraConfig::default()
    })
}

impl PyEpisode {
    fn build(
        scene: Scene,
        instruction: String,
        cam: CameraConfig,
        resampled: u32,
    ) -> PyResult<Self> {
        Ok(PyEpisode {
            robot: Robot::ur5().map_err(sim)?,
            scene,
            instruction,
            camera: cam,
            scene_resampled: resampled,
            world: None,
            last_frame: None,
            outcome: None,
        })
    }

    fn hwc<'py>(&self, py: Python<'py>, bytes: Vec<u8>) -> PyResult<Bound<'py, PyAny>> {
        let (h, w) = (self.camera.height as usize, self.camera.width as usize);
        array(py, bytes, &[h, w, 3])
    }

    fn world(&mut self) -> PyResult<&mut World> {
        self.world.as_mut().ok_or_else(|| {
            PyRuntimeError::new_err("the episode is not running (reset the env first)")
        })
    }
}

#[pymethods]
impl PyEpisode {
    /// Scenario `index` of the evaluation condition `condition` for the evaluation seed
    /// `seed`: exactly the scene and command `mpn.evaluate` (and `cargo xtask eval`) uses.
    #[staticmethod]
    fn scenario(
        py: Python<'_>,
        condition: &str,
        seed: u64,
        index: u64,
        height: u32,
        width: u32,
    ) -> PyResult<Self> {
        let c: EvalCondition = condition.parse().map_err(eval)?;
        let cam = camera(height, width)?;
        let s = py.detach(|| {
            guard(|| {
                let robot = Robot::ur5().map_err(sim)?;
                scenario(c, seed, index, &DemoConfig::default(), &robot).map_err(eval)
            })
        })?;
        Self::build(s.scene, s.instruction.text, cam, s.resampled)
    }

    /// A typed command on the scene `scene_seed` makes (`bowls` bowls, default 3–5), as
    /// `cargo xtask run`: the target is the one bowl the command's words fit.
    #[staticmethod]
    #[pyo3(signature = (scene_seed, bowls, instruction, height, width))]
    fn command(
        scene_seed: u64,
        bowls: Option<usize>,
        instruction: &str,
        height: u32,
        width: u32,
    ) -> PyResult<Self> {
        let spec = match bowls {
            Some(k) if (1..=MAX_BOWLS).contains(&k) => SceneSpec {
                bowls: k..=k,
                condition: None,
            },
            Some(k) => return Err(invalid("bowls", format!("{k}, expected 1..={MAX_BOWLS}"))),
            None => SceneSpec::default(),
        };
        let cam = camera(height, width)?;
        let mut scene = guard(|| sample_scene(scene_seed, &spec).map_err(sim))?;
        let sentence = normalize_sentence(instruction).map_err(eval)?;
        let matching = parse_target(&sentence).matching(&scene);
        match matching.as_slice() {
            [one] => scene.target = *one,
            _ => {
                return Err(invalid(
                    "instruction",
                    format!(
                        "\"{sentence}\" must fit exactly one bowl of scene {scene_seed}, but fits {matching:?}"
                    ),
                ))
            }
        }
        Self::build(scene, sentence, cam, 0)
    }

    /// A given scene (a dict as `info["scene"]` holds it) with a given command.
    #[staticmethod]
    fn custom(
        scene: &Bound<'_, PyAny>,
        instruction: &str,
        height: u32,
        width: u32,
    ) -> PyResult<Self> {
        let scene = scene_from_python(scene)?;
        let sentence = normalize_sentence(instruction).map_err(eval)?;
        Self::build(scene, sentence, camera(height, width)?, 0)
    }

    /// The command.
    #[getter]
    fn instruction(&self) -> &str {
        &self.instruction
    }

    /// The scene as a dict (`mpn_sim::Scene`'s serde form: bowls, target, start_joints,
    /// seed).
    #[getter]
    fn scene<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.scene)
    }

    /// Scene samples rejected before this scene (evaluation scenarios only).
    #[getter]
    fn resampled(&self) -> u32 {
        self.scene_resampled
    }

    /// Index of the target bowl.
    #[getter]
    fn target(&self) -> usize {
        self.scene.target
    }

    /// Start joints and the closed gripper, float32 (7,).
    fn start_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        array(py, start_state(&self.scene.start_joints), &[7])
    }

    /// The image the policy was trained on: the table and bowls, no arm and no cube
    /// (`mpn_sim::render`), uint8 (H, W, 3).
    fn image<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let img = guard(|| Ok(render(&self.scene, &self.camera).into_raw()))?;
        self.hwc(py, img)
    }

    /// The current state drawn with the arm and the cube (`mpn_sim::World::render`),
    /// uint8 (H, W, 3); after `execute`, the last state before the outcome was judged.
    fn live_image<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let img = guard(|| {
            Ok(match (&self.world, &self.last_frame) {
                (Some(w), _) => w.render(&self.camera).into_raw(),
                (None, Some(f)) => f.clone(),
                (None, None) => World::new(&self.robot, &self.scene, DemoConfig::default().dt)
                    .map_err(sim)?
                    .render(&self.camera)
                    .into_raw(),
            })
        })?;
        self.hwc(py, img)
    }

    /// Executes a whole (T, 7) trajectory sampled every `dt` seconds, by
    /// `mpn_sim::execute`'s rules; a trajectory it would reject (wrong length, bad dt,
    /// non-finite values, joints past their limits) is a `ValueError` here. Returns the
    /// outcome dict.
    fn execute<'py>(
        &mut self,
        py: Python<'py>,
        trajectory: &Bound<'py, PyAny>,
        dt: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let rows = rows7(&shaped(trajectory, "action", &[None, Some(7)])?);
        validate_trajectory(&self.robot, &rows, dt).map_err(|f| invalid("action", f))?;
        let (robot, scene, cam) = (&self.robot, &self.scene, &self.camera);
        let (frame, outcome) = py.detach(|| {
            guard(|| {
                let mut world = World::new(robot, scene, dt).map_err(sim)?;
                for row in &rows {
                    if world.step(&row.map(f64::from)).map_err(sim)?.is_ended() {
                        break;
                    }
                }
                let frame = world.render(cam).into_raw();
                Ok((frame, world.finish()))
            })
        })?;
        self.world = None;
        self.last_frame = Some(frame);
        let d = outcome_dict(py, &outcome, self.scene.target)?;
        self.outcome = Some(outcome);
        Ok(d)
    }

    /// Starts stepping with control period `dt`: the first sample is the start
    /// configuration (gripper closed).
    fn begin(&mut self, dt: f64) -> PyResult<()> {
        let mut world = World::new(&self.robot, &self.scene, dt).map_err(sim)?;
        let first = world.joints();
        guard(|| world.step(&first).map_err(sim))?;
        self.world = Some(world);
        self.last_frame = None;
        self.outcome = None;
        Ok(())
    }

    /// Commands the next sample (6 joint angles and the gripper, (7,)); returns whether the
    /// outcome is decided. A bad target (shape, non-finite, past a limit) is a
    /// `ValueError` and changes nothing.
    fn step(&mut self, target: &Bound<'_, PyAny>) -> PyResult<bool> {
        let t = shaped(target, "action", &[Some(7)])?;
        let world = self.world()?;
        let phase = guard(|| world.step(&t.data).map_err(sim))?;
        Ok(phase.is_ended())
    }

    /// Ends the stepped episode and judges it (`mpn_sim::World::finish`): the outcome
    /// dict.
    fn finish<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let world = self.world.take().ok_or_else(|| {
            PyRuntimeError::new_err("the episode is not running (reset the env first)")
        })?;
        let frame = guard(|| Ok(world.render(&self.camera).into_raw()))?;
        let outcome = py.detach(|| guard(|| Ok(world.finish())))?;
        self.last_frame = Some(frame);
        let d = outcome_dict(py, &outcome, self.scene.target)?;
        self.outcome = Some(outcome);
        Ok(d)
    }

    /// The arm at the latest sample (6 joints and the gripper), float32 (7,).
    fn joints<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let q = self.world()?.joints();
        array(py, q.map(|v| v as f32).to_vec(), &[7])
    }

    /// Samples commanded so far.
    fn steps(&mut self) -> PyResult<usize> {
        Ok(self.world()?.steps())
    }

    /// The joint limits (lower, upper) of the six arm joints, radians.
    #[staticmethod]
    fn joint_limits() -> PyResult<Vec<(f64, f64)>> {
        Ok(Robot::ur5().map_err(sim)?.joint_limits().to_vec())
    }
}
