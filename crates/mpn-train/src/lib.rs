//! Training and evaluation: the MPN assembly, instructions, datasets, training loop and
//! metrics. The one crate that knows all the others.
//!
//! Data's one-way trip: scenario ([`mpn_sim`]) → demonstration + image + sentence
//! ([`instruct`], [`dataset`]) → shard → batch → MPN → DMP params → rollout → loss.

pub mod atomic;
pub mod checkpoint;
pub mod data;
pub mod dataset;
mod error;
pub mod eval;
pub mod instruct;
pub mod model;
pub mod optim;
pub mod plot;
pub mod policy;
pub mod stats;
pub mod train;
pub mod vocab;

pub use error::{Result, TrainError};
