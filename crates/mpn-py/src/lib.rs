//! `mpn._mpn`, the native half of the `mpn` Python package (`python/`): thin pyo3 bindings
//! over the workspace crates. Logic stays in the crates; this crate converts arguments
//! (numpy arrays, dicts) and maps errors to Python exceptions ([`errors`]), and no Rust
//! panic reaches the interpreter ([`errors::guard`]).
//!
//! * [`evaluate::evaluate`] — `mpn_eval::evaluate` of a Python callable
//!   ([`policy::PyPolicy`], GIL released while the physics runs), a checkpoint or the
//!   scripted demonstrator;
//! * [`checkpoint::PyMpnPolicy`] — `mpn_train::MpnPolicy`;
//! * [`scripted::PyScriptedPolicy`] — `mpn_sim::demonstrate`;
//! * [`env::PyEpisode`] — one episode of `mpn.BinningEnv` (scenario, images, stepping);
//! * [`dmp::PyDmp`] — `mpn_dmp::Dmp` (rollout, its VJP, fit);
//! * [`dataset`] — `mpn_data` datasets as numpy arrays.

pub mod checkpoint;
pub mod convert;
pub mod dataset;
pub mod dmp;
pub mod env;
pub mod errors;
pub mod evaluate;
pub mod policy;
pub mod scripted;

use pyo3::prelude::*;

/// Panics on purpose, behind [`errors::guard`]: the tests check that it arrives as a
/// `RuntimeError`.
#[pyfunction]
fn _panic_for_test() -> PyResult<()> {
    errors::guard(|| panic!("deliberate panic for the boundary test"))
}

/// The module `mpn._mpn`.
#[pymodule]
fn _mpn(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::load_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::generate_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::encode_png, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add_class::<checkpoint::PyMpnPolicy>()?;
    m.add_class::<scripted::PyScriptedPolicy>()?;
    m.add_class::<env::PyEpisode>()?;
    m.add_class::<dmp::PyDmp>()?;
    m.add("EVAL_VERSION", mpn_eval::EVAL_VERSION)?;
    m.add(
        "CONDITIONS",
        mpn_eval::EvalCondition::ALL.map(|c| c.name()).to_vec(),
    )?;
    Ok(())
}
