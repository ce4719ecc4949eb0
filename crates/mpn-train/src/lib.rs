//! Training and evaluation: the MPN assembly, instructions, datasets, training loop and
//! metrics. The one crate that knows all the others.
//!
//! Data's one-way trip: scenario ([`mpn_sim`]) → demonstration + image + sentence
//! ([`instruct`], [`dataset`]) → shard → batch → MPN → DMP params → rollout → loss.

pub mod atomic;
pub mod dataset;
mod error;
pub mod instruct;
pub mod optim;

pub use error::{Result, TrainError};
