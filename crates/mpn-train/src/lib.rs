//! The MPN and its training: the network assembly ([`model`]: n-gram CNN → residual
//! encoder → heads → DMP), the run's word vectors and tokenizer ([`vocab`]), the loader
//! that turns an `mpn-data` dataset into in-memory splits ([`data`]), batching, the loss,
//! AdamW, the training loop with crash-safe checkpoints and exact resume, metrics, and
//! [`MpnPolicy`]: a checkpoint loaded as an `mpn_eval::Policy`.
//!
//! Data's one-way trip: dataset ([`mpn_data`]) → [`data::SplitData`] → [`batch::Batch`] →
//! [`model::Mpn`] → DMP params → rollout → [`loss`]; at evaluation a checkpoint becomes a
//! policy that `mpn_eval` runs in physics. Inference ([`checkpoint`]) reads the run
//! directory ([`run`]) and never the training loop.

mod adamw_update;
pub mod batch;
pub mod calibration;
pub mod checkpoint;
pub mod config;
pub mod data;
mod error;
pub mod landing;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod optim;
pub mod run;
pub mod similarity;
pub mod trainer;
pub mod vocab;

pub use checkpoint::MpnPolicy;
pub use config::{RunConfig, TrainParams};
pub use error::{Result, TrainError};
pub use trainer::{train, train_on, TrainOptions, TrainSummary};
