//! Every seed and RNG stream of mpn's data, in one place.
//!
//! A scene seed is `mix(key(seed) ^ word)` where `mix` is the splitmix64 finalizer (a
//! bijection of u64) and `word` packs a domain byte in bits 56..64 with an index below it.
//! Training words use domain 0x01 (attempt in bits 40..56, episode index in bits 0..40);
//! evaluation words use domain 0x80 | tag (index in bits 0..56). For one dataset seed the
//! words of different domains differ, XOR with the same key keeps them different and `mix`
//! is injective, so an evaluation seed can never equal a training scene seed.
//!
//! Per-episode and per-scenario randomness (condition, sentences, invalid commands) comes
//! from ChaCha8 *streams* of one seed: the `STREAM_*` constants below are the stream
//! numbers, each used for exactly one purpose.

const DOMAIN_TRAIN: u64 = 0x01;
const DOMAIN_EVAL: u64 = 0x80;
/// Bits of the episode index in a training scene seed's word.
pub(crate) const INDEX_BITS: u32 = 40;

/// Dataset episode streams (seeded by [`stream_seed`]): the condition of the episode.
pub const STREAM_CONDITION: u64 = 1;
/// Dataset episode stream: the training-vocabulary command.
pub const STREAM_SENTENCE: u64 = 2;
/// Dataset episode stream: the held-out-vocabulary command of a validation episode.
pub const STREAM_HELD_OUT: u64 = 3;

/// Evaluation scenario streams (seeded by the scene seed): the valid command.
pub const STREAM_COMMAND: u64 = 1;
/// Evaluation scenario stream: the invalid command of an uncertainty scenario.
pub const STREAM_INVALID: u64 = 2;
/// Scene-seed stream of the training-time invalid command (outlier exposure), distinct
/// from every stream the dataset and the evaluation draw from a scene seed.
pub const STREAM_TRAIN_INVALID: u64 = 7;

/// [`eval_seed`] tag of the six-bowl scenes (tags 0–3 are [`crate::condition_code`]s: the
/// held-out-words and the three feature conditions).
pub const TAG_SIX_BOWLS: u8 = 4;
/// [`eval_seed`] tag of the uncertainty scenes (valid vs invalid commands).
pub const TAG_UNCERTAINTY: u8 = 5;
/// [`eval_seed`] tag of the misspelled-command scenes.
pub const TAG_TYPOS: u8 = 6;
/// [`eval_seed`] tag of the scenes that calibrate a policy's goal-spread threshold.
pub const TAG_CALIBRATION: u8 = 7;
/// Bit position of the attempt number in the index passed to [`eval_seed`] by
/// [`scenario_seed`].
const ATTEMPT_SHIFT: u32 = 40;
/// Highest evaluation scenario index: indices live in the low `ATTEMPT_SHIFT` (40) bits,
/// the resampling attempt above them.
pub const MAX_SCENARIO_INDEX: u64 = (1 << ATTEMPT_SHIFT) - 1;

/// The splitmix64 output function (a bijection of `u64`).
pub(crate) fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn key(seed: u64) -> u64 {
    // "mpn-data" in ASCII, so seed 0 does not give key 0.
    mix(seed ^ 0x6d70_6e2d_6461_7461).wrapping_add(0x9e37_79b9_7f4a_7c15)
}

/// The scene seed of training/validation episode `index` of the dataset with `seed`
/// (the seed passed to [`mpn_sim::sample_scene`] when its first demonstration succeeds).
/// Same as [`scene_seed`]`(seed, index, 0)`.
pub fn episode_seed(seed: u64, index: u64) -> u64 {
    scene_seed(seed, index, 0)
}

/// The scene seed of attempt `attempt` of episode `index`: episodes whose demonstration
/// fails are resampled with attempts 1, 2, … . `index` is taken modulo 2^40 and `attempt`
/// modulo 2^16.
pub fn scene_seed(seed: u64, index: u64, attempt: u32) -> u64 {
    let word = (DOMAIN_TRAIN << 56)
        | ((attempt as u64 & 0xffff) << INDEX_BITS)
        | (index & ((1 << INDEX_BITS) - 1));
    mix(key(seed) ^ word)
}

/// The scene seed of evaluation scene `index` in the evaluation domain `tag` (use
/// [`crate::condition_code`] for the four conditions; any tag below 128 is a separate
/// domain, e.g. 4 for six-bowl scenes, 5 for invalid-target scenes). For the same `seed` it
/// never equals any [`scene_seed`] of a training or validation episode (any index, any
/// attempt), nor an evaluation seed of another tag or index. `tag` is taken modulo 128
/// and `index` modulo 2^56.
pub fn eval_seed(seed: u64, tag: u8, index: u64) -> u64 {
    let word = ((DOMAIN_EVAL | (tag as u64 & 0x7f)) << 56) | (index & ((1 << 56) - 1));
    mix(key(seed) ^ word)
}

/// The seed of attempt `attempt` of evaluation scenario `index` in the domain `tag`:
/// `eval_seed(seed, tag, index + attempt · 2^40)`.
pub fn scenario_seed(seed: u64, tag: u8, index: u64, attempt: u32) -> u64 {
    eval_seed(
        seed,
        tag,
        (index & MAX_SCENARIO_INDEX) | ((attempt as u64) << ATTEMPT_SHIFT),
    )
}

/// The seed of the per-episode ChaCha8 streams (condition, sentences).
pub fn stream_seed(seed: u64, index: u64) -> u64 {
    mix(episode_seed(seed, index) ^ 0x5e17_e2ce_0000_0000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix_is_a_bijection_on_a_sample() {
        let mut v: Vec<u64> = (0..100_000u64).map(mix).collect();
        v.sort_unstable();
        v.dedup();
        assert_eq!(v.len(), 100_000);
    }
}
