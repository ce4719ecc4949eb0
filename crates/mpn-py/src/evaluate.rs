//! `mpn.evaluate`: `mpn_eval::evaluate` for a Python policy, a checkpoint or the scripted
//! demonstrator, returning the report in the JSON schema of `cargo xtask eval`.

use mpn_eval::{
    evaluate as run_eval, EvalCondition, EvalOptions, EvalReport, Policy, ScriptedPolicy,
};
use mpn_sim::{CameraConfig, DemoConfig};
use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::checkpoint::PyMpnPolicy;
use crate::convert::{to_python, type_name};
use crate::errors::{eval, guard, invalid};
use crate::policy::{PyPolicy, SignalProgress};
use crate::scripted::PyScriptedPolicy;

/// `mc_samples` when neither the caller nor the policy says otherwise (`cargo xtask
/// eval`'s default).
const DEFAULT_MC_SAMPLES: usize = 30;

/// The image size of the paper preset, which the shipped checkpoint was trained on.
const DEFAULT_IMAGE_SIZE: u32 = 96;

/// Conditions from a list of names or one comma-separated string.
pub fn parse_conditions(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<EvalCondition>> {
    let Some(obj) = obj else {
        return Ok(EvalCondition::ALL.to_vec());
    };
    let names: Vec<String> = if let Ok(s) = obj.cast::<PyString>() {
        s.to_str()?
            .split(',')
            .map(|p| p.trim().to_string())
            .collect()
    } else {
        obj.extract()
            .map_err(|_| invalid("conditions", "expected a list of condition names"))?
    };
    names
        .iter()
        .map(|n| n.parse::<EvalCondition>().map_err(eval))
        .collect()
}

/// Camera of a non-checkpoint policy: the training camera at `image_size` (an int or
/// (height, width)).
pub fn camera_for(image_size: Option<&Bound<'_, PyAny>>) -> PyResult<CameraConfig> {
    let (h, w) = match image_size {
        None => (DEFAULT_IMAGE_SIZE, DEFAULT_IMAGE_SIZE),
        Some(s) => match s.extract::<u32>() {
            Ok(n) => (n, n),
            Err(_) => s
                .extract::<(u32, u32)>()
                .map_err(|_| invalid("image_size", "expected an int or a (height, width) pair"))?,
        },
    };
    if !(1..=2048).contains(&h) || !(1..=2048).contains(&w) {
        return Err(invalid(
            "image_size",
            format!("{h}×{w} is outside 1..=2048"),
        ));
    }
    Ok(CameraConfig {
        width: w,
        height: h,
        ..CameraConfig::default()
    })
}

enum Evaluated<'a> {
    Checkpoint(&'a PyMpnPolicy),
    Scripted,
    Python(PyPolicy),
}

/// Evaluates `policy` in physics on the evaluation's scenes: `cargo xtask eval` for any
/// policy, with the same scenes, seeds, statistics and report.
///
/// `policy` is an `mpn.MpnPolicy` (run natively), an `mpn.ScriptedPolicy` (the scripted
/// demonstrations of the evaluation's scenes), or any callable `policy(obs) -> action`:
/// `obs` is `{"image": uint8 (H, W, 3), "instruction": str, "joints": float32 (7,)}`, the
/// action a (T, 7) array of joint samples `dt` apart (default 0.025 s) or a dict with
/// `"trajectory"` and optionally `"dt"`, `"goal"`, `"unknown_words"`. A policy with an
/// `act_batch(observations)` method gets each batch of `batch_size` observations in one
/// call. Goal samples for the uncertainty test come from `sample_goals(observations,
/// passes)` → (N, passes, 7), or from `"goal_samples"` (passes, 7) in the dict `policy`
/// returns when `obs["mc_samples"]` is set. `mc_samples=None` is the policy's default:
/// `MpnPolicy.mc_samples`, 30 for the scripted demonstrator and for policies with
/// `sample_goals`, otherwise 0 (no uncertainty test). Trajectories the simulator rejects
/// (NaN, joint limits, length) are failed episodes, as in `cargo xtask eval`; malformed
/// actions are `ValueError`; an exception raised by the policy is raised again, as is.
/// Returns the report as a dict (schema: `docs/evaluation.md`).
#[pyfunction]
#[pyo3(signature = (
    policy, episodes = 500, seed = 0, conditions = None, mc_samples = None,
    uncertainty_scenes = None, batch_size = 64, image_size = None, dt = None,
    label = None, keep_episodes = true
))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate<'py>(
    py: Python<'py>,
    policy: &Bound<'py, PyAny>,
    episodes: usize,
    seed: u64,
    conditions: Option<&Bound<'py, PyAny>>,
    mc_samples: Option<usize>,
    uncertainty_scenes: Option<usize>,
    batch_size: usize,
    image_size: Option<&Bound<'py, PyAny>>,
    dt: Option<f64>,
    label: Option<String>,
    keep_episodes: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let conditions = parse_conditions(conditions)?;
    let checkpoint = policy.cast::<PyMpnPolicy>().ok().map(|p| p.get());
    let scripted = policy.cast::<PyScriptedPolicy>().is_ok();
    let (target, camera, default_mc, default_label) = if let Some(p) = checkpoint {
        if image_size.is_some() {
            return Err(invalid(
                "image_size",
                "a checkpoint sees the images of its training camera; leave image_size out",
            ));
        }
        let label = p.inner.dir().display().to_string();
        (
            Evaluated::Checkpoint(p),
            p.inner.camera(),
            p.mc_samples,
            label,
        )
    } else if scripted {
        let cam = camera_for(image_size)?;
        (
            Evaluated::Scripted,
            cam,
            DEFAULT_MC_SAMPLES,
            "scripted".to_string(),
        )
    } else {
        if !policy.is_callable() {
            return Err(invalid(
                "policy",
                format!(
                    "expected a callable obs -> action, got {}",
                    type_name(policy)
                ),
            ));
        }
        let cam = camera_for(image_size)?;
        let dt = dt.unwrap_or(DemoConfig::default().dt);
        let mc = if PyPolicy::has_sample_goals(policy)? {
            DEFAULT_MC_SAMPLES
        } else {
            0
        };
        let size = (cam.height as usize, cam.width as usize);
        let bridge = PyPolicy::new(policy.clone().unbind(), size, dt);
        (
            Evaluated::Python(bridge),
            cam,
            mc,
            format!("python:{}", type_name(policy)),
        )
    };
    let opts = EvalOptions {
        checkpoint: label.unwrap_or(default_label),
        episodes,
        seed,
        mc_samples: mc_samples.unwrap_or(default_mc),
        uncertainty_scenes,
        camera,
        conditions,
        batch_size,
        keep_episodes,
        ..EvalOptions::default()
    };
    let progress = SignalProgress::default();
    let report: PyResult<EvalReport> = py.detach(|| {
        guard(|| {
            let run = |p: &dyn Policy| run_eval(p, &opts, &progress).map_err(eval);
            match &target {
                Evaluated::Checkpoint(p) => run(&p.inner),
                Evaluated::Scripted => run(&ScriptedPolicy::for_evaluation(&opts).map_err(eval)?),
                Evaluated::Python(p) => run(p),
            }
        })
    });
    let report = match (report, progress.take()) {
        (Err(_), Some(interrupt)) => return Err(interrupt),
        (r, _) => r?,
    };
    to_python(py, &report)
}
