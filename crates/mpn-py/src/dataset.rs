//! Datasets on numpy: `mpn.load_dataset` (`mpn_data::Dataset::open`, verified, per split),
//! `mpn.generate_dataset` (`mpn_data::generate` of a preset) and the PNG encoder the
//! LeRobot export uses.

use std::path::PathBuf;

use mpn_data::{generate, DataPreset, DataSplit, Dataset, EpisodeBatch, GenOptions, NoProgress};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::convert::{array, shaped, to_python};
use crate::errors::{data, guard, invalid};

/// One split's arrays: row `i` of each is episode `episodes[i]`.
fn split_dict<'py>(py: Python<'py>, b: &EpisodeBatch) -> PyResult<Bound<'py, PyDict>> {
    let n = b.n;
    let d = PyDict::new(py);
    d.set_item("images", array(py, b.images.clone(), &[n, b.h, b.w, 3])?)?;
    d.set_item("joints", array(py, b.joints.clone(), &[n, b.t, 7])?)?;
    d.set_item("start_joints", array(py, b.start_joints.clone(), &[n, 6])?)?;
    d.set_item("target", array(py, b.target.clone(), &[n, 3])?)?;
    d.set_item("target_kind", array(py, b.target_kind.clone(), &[n, 3])?)?;
    d.set_item("target_index", array(py, b.target_index.clone(), &[n])?)?;
    let rows = mpn_data::schema::BOWL_ROWS;
    let cols = mpn_data::schema::BOWL_COLS;
    d.set_item("bowls", array(py, b.bowls.clone(), &[n, rows, cols])?)?;
    d.set_item("bowl_count", array(py, b.bowl_count.clone(), &[n])?)?;
    d.set_item("conditions", array(py, b.conditions.clone(), &[n])?)?;
    d.set_item("episodes", array(py, b.episodes.clone(), &[n])?)?;
    d.set_item("scene_seeds", array(py, b.scene_seeds.clone(), &[n])?)?;
    d.set_item("resampled", array(py, b.resampled.clone(), &[n])?)?;
    d.set_item("sentences", &b.sentences)?;
    d.set_item("held_out_sentences", &b.held_out_sentences)?;
    d.set_item("dt", b.dt)?;
    Ok(d)
}

/// Opens and verifies the dataset in `dir` (checksums, shapes, counts) and returns
/// `{"train": {...}, "validation": {...}, "manifest": {...}}`: per split, `images`
/// uint8 (N, H, W, 3), `joints` float32 (N, T, 7), `start_joints` (N, 6), `target`
/// (N, 3), `target_kind` uint8 (N, 3), `target_index`, `bowls` float32 (N, 6, 6),
/// `bowl_count`, `conditions`, `episodes` uint64, `scene_seeds` uint64, `resampled`,
/// `sentences` (list of str), `held_out_sentences` (list of str or None) and `dt`.
/// A missing directory is `FileNotFoundError`, a corrupt one `ValueError`.
#[pyfunction]
pub fn load_dataset<'py>(py: Python<'py>, dir: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (ds, train, validation) = py.detach(|| {
        guard(|| {
            let ds = Dataset::open(&dir).map_err(data)?;
            let (t, v) = (ds.split(DataSplit::Train), ds.split(DataSplit::Validation));
            Ok((ds, t, v))
        })
    })?;
    let out = PyDict::new(py);
    out.set_item(DataSplit::Train.name(), split_dict(py, &train)?)?;
    out.set_item(DataSplit::Validation.name(), split_dict(py, &validation)?)?;
    out.set_item("manifest", to_python(py, ds.manifest())?)?;
    Ok(out)
}

/// Generates the dataset of `preset` (`tiny`, `quick`, `paper`) with `seed` into `out`,
/// optionally with `episodes` in total (`validation` of them for validation), as `cargo
/// xtask gen-data`; resumes a partial one. Returns `out`.
#[pyfunction]
#[pyo3(signature = (out, preset = "tiny", seed = 0, episodes = None, validation = None, force = false))]
pub fn generate_dataset(
    py: Python<'_>,
    out: PathBuf,
    preset: &str,
    seed: u64,
    episodes: Option<usize>,
    validation: Option<usize>,
    force: bool,
) -> PyResult<PathBuf> {
    let mut p = DataPreset::by_name(preset).map_err(data)?;
    if let Some(n) = episodes {
        p = p.with_episodes(n, validation).map_err(data)?;
    } else if validation.is_some() {
        return Err(invalid("validation", "only with `episodes`"));
    }
    let opts = GenOptions {
        config: p.config(seed),
        shard: None,
        force,
    };
    py.detach(|| guard(|| generate(&out, &opts, &NoProgress).map_err(data)))?;
    Ok(out)
}

/// PNG bytes of an RGB image, uint8 (H, W, 3).
#[pyfunction]
pub fn encode_png<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyBytes>> {
    let a = shaped(image, "image", &[None, None, Some(3)])?;
    if a.data.iter().any(|v| !(0.0..=255.0).contains(v)) {
        return Err(invalid("image", "values must be in 0..=255 (uint8)"));
    }
    let (h, w) = (a.shape[0] as u32, a.shape[1] as u32);
    let bytes: Vec<u8> = a.data.iter().map(|&v| v as u8).collect();
    let png = guard(|| {
        let img = image::RgbImage::from_raw(w, h, bytes)
            .ok_or_else(|| invalid("image", "size does not match its data"))?;
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png)
            .map_err(|e| invalid("image", e))?;
        Ok(out.into_inner())
    })?;
    Ok(PyBytes::new(py, &png))
}
