//! Vision: residual convolutional encoder over the image plus a sentence channel.
pub mod conv;
