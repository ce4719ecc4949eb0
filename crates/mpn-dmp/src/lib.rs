#![doc = include_str!("../README.md")]

mod block;
mod config;
mod dmp;
mod error;
mod fused;
mod kernel;
mod limit;
mod loss;
mod operator;
mod residual;
mod schedule;

pub use config::DmpConfig;
pub use dmp::{Dmp, DmpParams, Rollout};
pub use error::{DmpError, Result};
pub use loss::trajectory_mse;
