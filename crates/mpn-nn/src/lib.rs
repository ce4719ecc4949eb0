//! Neural-network pieces shared by the MPN's sentence encoder (`mpn-lang`), image encoder
//! (`mpn-vision`) and the network that joins them (`mpn-train`), which must not depend on
//! each other. Today that is one piece: [`SeededDropout`], inverted dropout whose masks come
//! from a [`DropoutRng`] — a seeded ChaCha stream that the caller owns and passes to every
//! forward pass in training mode — instead of candle's CPU RNG, which cannot be seeded. A
//! network that hands the same stream to all of its dropouts, and reseeds it before each
//! training step or batch of Monte-Carlo passes, draws the same masks on every run, so
//! training and resumed training are reproducible bit for bit.

mod dropout;
mod error;

pub use dropout::{DropoutRng, SeededDropout};
pub use error::{Error, Result};
