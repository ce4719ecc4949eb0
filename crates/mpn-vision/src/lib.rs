//! Vision: residual convolutional encoder over the image plus a sentence channel.
//!
//! (Crate docs are completed below.)

pub mod conv;
mod encoder;
mod error;
mod norm;

pub use encoder::{
    Activation, FastConv2d, ImageEncoder, Pooling, ResidualEncoder, ResidualEncoderConfig,
};
pub use error::{Error, Result};
pub use norm::{normalize_batch_hwc_u8, normalize_hwc_u8, Normalization};
