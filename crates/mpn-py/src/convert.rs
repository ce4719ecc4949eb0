//! Python values ↔ the crates' plain data: numpy arrays with checked shapes, observation
//! dicts, actions, scenes and JSON.

use mpn_eval::{Action, Observation};
use mpn_sim::{Bowl, Outcome, Scene, MAX_BOWLS};
use numpy::{AllowTypeChange, PyArray1, PyArrayLikeDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::errors::invalid;

/// A float array of any rank, converted from any array-like (lists, other dtypes).
pub struct FloatArray {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values, row-major.
    pub data: Vec<f64>,
}

/// Reads `obj` as a float array (any numeric dtype or nested sequence); the error names
/// `what`.
pub fn float_array(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<FloatArray> {
    // numpy would drop the imaginary part with only a warning.
    let kind = obj
        .getattr_opt("dtype")?
        .and_then(|d| d.getattr_opt("kind").ok().flatten());
    if let Some(k) = kind.and_then(|k| k.extract::<String>().ok()) {
        if k == "c" {
            return Err(invalid(what, "expected a real array, got a complex one"));
        }
    }
    let arr: PyArrayLikeDyn<'_, f64, AllowTypeChange> = obj.extract().map_err(|e| {
        invalid(
            what,
            format!("expected a numeric array, got {}: {e}", type_name(obj)),
        )
    })?;
    Ok(FloatArray {
        shape: arr.shape().to_vec(),
        data: arr.as_array().iter().copied().collect(),
    })
}

/// Reads `obj` as a float array of shape `expect` (`None` = any size on that axis).
pub fn shaped(
    obj: &Bound<'_, PyAny>,
    what: &str,
    expect: &[Option<usize>],
) -> PyResult<FloatArray> {
    let a = float_array(obj, what)?;
    let ok = a.shape.len() == expect.len()
        && a.shape
            .iter()
            .zip(expect)
            .all(|(&n, e)| e.is_none_or(|e| e == n));
    if !ok {
        let want: Vec<String> = expect
            .iter()
            .map(|e| e.map_or("*".to_string(), |n| n.to_string()))
            .collect();
        return Err(invalid(
            what,
            format!("expected shape ({}), got {:?}", want.join(", "), a.shape),
        ));
    }
    Ok(a)
}

/// The Python type name of `obj`, for messages.
pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// Rows of 7 `f32` values from a (T, 7) float array.
pub fn rows7(a: &FloatArray) -> Vec<[f32; 7]> {
    a.data
        .chunks_exact(7)
        .map(|c| std::array::from_fn(|i| c[i] as f32))
        .collect()
}

/// A numpy array of `data` with `shape`.
pub fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data)
        .reshape(shape.to_vec())?
        .into_any())
}

/// The observation a Python policy sees: `image` uint8 (H, W, 3), `instruction` str,
/// `joints` float32 (7,) (start joints and the closed gripper, 1.0).
pub fn observation_dict<'py>(
    py: Python<'py>,
    obs: &Observation<'_>,
    (h, w): (usize, usize),
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("image", array(py, obs.image.to_vec(), &[h, w, 3])?)?;
    d.set_item("instruction", obs.sentence)?;
    d.set_item("joints", array(py, start_state(&obs.start_joints), &[7])?)?;
    Ok(d)
}

/// Start joints plus the closed gripper, as `f32`.
pub fn start_state(q: &[f64; 6]) -> Vec<f32> {
    q.iter().map(|&v| v as f32).chain([1.0]).collect()
}

/// A policy's answer: a (T, 7) array, or a dict with `trajectory` and optionally `dt`,
/// `goal` (7,) and `unknown_words`. The goal defaults to the last sample.
pub fn action_from_py(obj: &Bound<'_, PyAny>, default_dt: f64) -> PyResult<Action> {
    let (traj_obj, dict) = match obj.cast::<PyDict>() {
        Ok(d) => {
            let t = d.get_item("trajectory")?.ok_or_else(|| {
                invalid(
                    "action",
                    "a dict action needs a `trajectory` entry (a (T, 7) array)",
                )
            })?;
            (t, Some(d))
        }
        Err(_) => (obj.clone(), None),
    };
    let traj = rows7(&shaped(&traj_obj, "action.trajectory", &[None, Some(7)])?);
    let mut action = Action {
        dt: default_dt,
        goal: traj.last().copied().unwrap_or([0.0; 7]),
        trajectory: traj,
        ..Action::default()
    };
    if let Some(d) = dict {
        if let Some(dt) = d.get_item("dt")? {
            action.dt = dt
                .extract::<f64>()
                .map_err(|e| invalid("action.dt", format!("expected a number: {e}")))?;
        }
        if let Some(g) = d.get_item("goal")? {
            let g = shaped(&g, "action.goal", &[Some(7)])?;
            action.goal = std::array::from_fn(|i| g.data[i] as f32);
        }
        if let Some(u) = d.get_item("unknown_words")? {
            action.unknown_words = u.extract().map_err(|e| {
                invalid(
                    "action.unknown_words",
                    format!("expected a list of str: {e}"),
                )
            })?;
        }
    }
    Ok(action)
}

/// `passes` goals of 7 values from a (passes, 7) array.
pub fn goal_samples(obj: &Bound<'_, PyAny>, passes: usize) -> PyResult<Vec<[f32; 7]>> {
    Ok(rows7(&shaped(
        obj,
        "goal_samples",
        &[Some(passes), Some(7)],
    )?))
}

/// The plain-data form of a serde value, through Python's `json` module.
pub fn to_python<'py, T: serde::Serialize>(py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A serde value without floats (e.g. a bowl kind) from its plain-data form, through
/// Python's `json` module.
fn from_python<T: serde::de::DeserializeOwned>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<T> {
    let text: String = obj
        .py()
        .import("json")?
        .call_method1("dumps", (obj,))
        .and_then(|s| s.extract())
        .map_err(|e| invalid(what, format!("not JSON-like data: {e}")))?;
    serde_json::from_str(&text).map_err(|e| invalid(what, e))
}

fn item<'py>(obj: &Bound<'py, PyAny>, key: &str, what: &str) -> PyResult<Bound<'py, PyAny>> {
    obj.get_item(key)
        .map_err(|_| invalid(what, format!("missing `{key}`")))
}

fn number<'py, T>(obj: &Bound<'py, PyAny>, key: &str, what: &str) -> PyResult<T>
where
    T: for<'a> pyo3::FromPyObject<'a, 'py>,
{
    let v = item(obj, key, what)?;
    v.extract()
        .map_err(|_| invalid(what, format!("`{key}` must be a number of the right kind")))
}

/// A scene from its dict form (as `info["scene"]` gives it), checked so that nothing
/// downstream can index out of bounds or meet a non-finite pose. Floats are read as
/// Python floats, so a scene survives the round trip bit for bit.
pub fn scene_from_python(obj: &Bound<'_, PyAny>) -> PyResult<Scene> {
    let what = "scene";
    let mut bowls = Vec::new();
    for b in item(obj, "bowls", what)?
        .try_iter()
        .map_err(|_| invalid(what, "`bowls` must be a list"))?
    {
        let b = b?;
        bowls.push(Bowl {
            kind: from_python(&item(&b, "kind", "scene.bowls")?, "scene.bowls.kind")?,
            x: number(&b, "x", "scene.bowls")?,
            y: number(&b, "y", "scene.bowls")?,
            yaw: number(&b, "yaw", "scene.bowls")?,
        });
    }
    let start: Vec<f64> = item(obj, "start_joints", what)?
        .extract()
        .map_err(|_| invalid(what, "`start_joints` must be 6 numbers"))?;
    let start_joints: [f64; 6] = start
        .try_into()
        .map_err(|_| invalid(what, "`start_joints` must be 6 numbers"))?;
    let scene = Scene {
        bowls,
        target: number(obj, "target", what)?,
        start_joints,
        seed: number(obj, "seed", what)?,
    };
    let n = scene.bowls.len();
    if n == 0 || n > MAX_BOWLS {
        return Err(invalid(
            what,
            format!("{n} bowls, expected 1..={MAX_BOWLS}"),
        ));
    }
    if scene.target >= n {
        return Err(invalid(
            what,
            format!("target {} but the scene has {n} bowls", scene.target),
        ));
    }
    let finite = scene
        .bowls
        .iter()
        .flat_map(|b| [b.x, b.y, b.yaw])
        .chain(scene.start_joints)
        .all(f64::is_finite);
    if !finite {
        return Err(invalid(what, "bowl poses and start joints must be finite"));
    }
    Ok(scene)
}

/// An episode's outcome as a dict: `success`, `failure` (snake_case tag or None),
/// `failure_detail`, `landed_in`, `landing` ([x, y, z] or None), `target`,
/// `target_error_cm` (None when the cube did not come to rest on the table),
/// `release_time`, `time_to_rest`.
pub fn outcome_dict<'py>(
    py: Python<'py>,
    o: &Outcome,
    target: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("success", o.success)?;
    d.set_item(
        "failure",
        o.failure.as_ref().map(|f| mpn_eval::failure_name(f)),
    )?;
    d.set_item("failure_detail", o.failure.as_ref().map(|f| f.to_string()))?;
    d.set_item("landed_in", o.landed_in)?;
    let landing = o.landing.iter().all(|v| v.is_finite()).then_some(o.landing);
    d.set_item("landing", landing.map(|l| PyList::new(py, l)).transpose()?)?;
    d.set_item("target", target)?;
    d.set_item(
        "target_error_cm",
        mpn_eval::landed(o).then_some(o.target_error_cm),
    )?;
    d.set_item("release_time", o.release_time)?;
    d.set_item("time_to_rest", o.time_to_rest)?;
    Ok(d)
}
