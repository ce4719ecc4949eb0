//! Neural-network pieces shared by the MPN's sentence encoder (`mpn-lang`), image encoder
//! (`mpn-vision`) and the network that joins them (`mpn-train`), which must not depend on
//! each other. The first is [`SeededDropout`], inverted dropout whose masks come
//! from a [`DropoutRng`] — a seeded ChaCha stream that the caller owns and passes to every
//! forward pass in training mode — instead of candle's CPU RNG, which cannot be seeded. A
//! network that hands the same stream to all of its dropouts, and reseeds it before each
//! training step or batch of Monte-Carlo passes, draws the same masks on every run, so
//! training and resumed training are reproducible bit for bit.
//!
//! Two more pieces serve the encoders' speed: [`tanh`], candle's `tanh` with the same values
//! and gradients but vectorised (both encoders' `tanh` activation), and [`pool`], the
//! thread pool (candle's own) that the custom CPU ops of `mpn-vision` and [`tanh`] run on;
//! [`Linear`], candle's linear layer as one op whose backward pass runs its two products on
//! two threads and needs no transpose node ([`linear`] on bare tensors); [`gemm`],
//! the single-threaded products on strided slices these ops call; and
//! [`softmax_last_dim`], candle's softmax values with the softmax's own backward pass, and
//! [`spatial_soft_argmax`], the image encoder's pooling, with its own backward pass too, as
//! [`relu_max`] is for the sentence encoder's n-gram banks. [`SeededNormal`] gives tests and
//! benches `Tensor::randn`'s inputs from a seeded stream, and [`seed_init`] a VarMap's weights.

pub mod cpu;
mod dropout;
mod error;
pub mod gemm;
mod linear;
mod normal;
pub mod pool;
mod relu_max;
mod soft_argmax;
mod softmax;
mod tanh;
pub mod vars;

pub use cpu::candle_row_sum;
pub use dropout::{DropoutRng, SeededDropout};
pub use error::{Error, Result};
pub use linear::{linear, Linear};
pub use normal::SeededNormal;
pub use relu_max::relu_max;
pub use soft_argmax::spatial_soft_argmax;
pub use softmax::softmax_last_dim;
pub use tanh::tanh;
pub use vars::{named_vars, seed_init};
