//! Vision: a residual convolutional image encoder conditioned on a sentence embedding, and
//! the fast CPU convolution it runs on.
//!
//! This crate knows nothing of DMPs, the simulator or language; it only sees an image batch
//! and a sentence embedding `e_s` produced elsewhere (e.g. by `mpn-lang`).
//!
//! # The encoder
//!
//! [`ResidualEncoder`] implements [`ImageEncoder`] (`B` images, `C = 3`, `e_s` from the
//! sentence encoder, channels `c_1, c_2, c_3` = 16/32/64 in the paper preset):
//!
//! ```text
//! image (B, 3, H, W) f32, normalised ─┐
//! sentence (B, e_s) ─Linear+tanh─▶ (B, H·W) ─reshape─▶ (B, 1, H, W) ─┴─cat─▶ x₀ (B, 4, H, W)
//! block i (c_{i-1} → c_i), spatial n → ⌈n/2⌉:
//!     h = ReLU(conv3×3, stride 2, pad 1 (x) + b₁)
//!     y = ReLU(conv3×3, stride 1, pad 1 (h) + b₂ + conv1×1, stride 2 (x) + b_s)   ← residual
//! x₃ (B, c₃, ⌈H/8⌉, ⌈W/8⌉) ─pooling─▶ dropout (train only) ─Linear─▶ e (B, E)
//! ```
//!
//! The number of blocks is `channels.len()`; [`Pooling::Flatten`] keeps spatial layout for
//! the output layer, [`Pooling::SpatialSoftmax`] keeps where each feature is strongest,
//! [`Pooling::GlobalAvg`] averages it away; with `film` the sentence also scales and shifts
//! every block's output (`film.{i}.{weight,bias}`). Weight names:
//! `sentence_map.{weight,bias}`, `blocks.{i}.{conv1,conv2,shortcut}.{weight,bias}` (candle's
//! conv layout `(C_out, C_in, k, k)`), `head.{weight,bias}`. Presets, equal to the
//! `[model.vision]` tables of `assets/configs/*.toml`: [`ResidualEncoderConfig::tiny`]
//! (64×64, 8/16/16, flatten, E = 32) and [`ResidualEncoderConfig::quick`] =
//! [`ResidualEncoderConfig::paper`] (96×96, 16/32/64, spatial soft-argmax, FiLM, E = 128).
//!
//! Images come from [`normalize_batch_hwc_u8`]: interleaved `u8` `H × W × C` →
//! `(B, C, H, W)` f32, `v/127.5 − 1 ∈ [−1, 1]` by default or per-channel mean/std.
//!
//! # The convolution
//!
//! candle 0.11's CPU `conv2d` runs far below its matmul (and its backward pass even more).
//! [`conv`] implements the convolution as im2col + one matmul in candle custom ops, chunked
//! over the batch so the column matrix stays in cache, with bias and ReLU fused
//! ([`conv::conv2d_fused`]), a second convolution and a residual sum fused into the same matmul
//! ([`conv::conv2d_sum`]), a whole residual block as one op ([`conv::residual_block`]: `h`
//! never enters candle's autograd graph and `x` gets one gradient), and several blocks in a
//! row as one op ([`conv::residual_trunk`], what the encoder runs: no block's output enters
//! the graph either). Values and gradients (input, weight, bias) are tested against
//! candle's `conv2d` and an independent reference; `benches/conv.rs` compares the speeds.
//!
//! # Performance
//!
//! docs/performance.md has the measured figures (`examples/vision_encoder_step.rs` and
//! `examples/vision_conv_compare.rs` time the encoder and the layers, `benches/conv.rs`
//! compares the speeds with candle's `conv2d`). Two process-level settings matter for
//! binaries:
//!
//! * `RAYON_NUM_THREADS` (e.g. the core count): without it candle 0.11 re-reads
//!   `/proc/cpuinfo` on every matmul (≈ 20 µs per call, hundreds of calls per step).
//! * glibc's allocator returns large freed blocks to the kernel and faults them back in
//!   every step; `MALLOC_MMAP_THRESHOLD_=4294967296 MALLOC_TRIM_THRESHOLD_=4294967296`, or
//!   another global allocator (xtask's is mimalloc with purging off), avoids that.

pub mod conv;
mod encoder;
mod error;
mod norm;

pub use encoder::{
    Activation, FastConv2d, ImageEncoder, Pooling, ResidualEncoder, ResidualEncoderConfig,
};
pub use error::{Error, Result};
pub use norm::{normalize_batch_hwc_u8, normalize_hwc_u8, Normalization};
