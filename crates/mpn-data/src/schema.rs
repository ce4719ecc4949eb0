//! The on-disk schema in one place: the format tag and version, the names, dtypes and
//! per-episode shapes of every shard tensor, and the layout constants they use. The
//! encoder and decoder in the `shard` module and the manifest refer to these names only.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::DatasetConfig;

/// `format` field of every manifest.
pub const FORMAT: &str = "mpn-dataset";
/// Version of the on-disk format (file layout, tensor names, dtypes, shapes).
pub const FORMAT_VERSION: u32 = 1;
/// Names of the 7 channels of `joints`: the six arm joints, then the gripper (1 closed …
/// 0 open).
pub const DOF_NAMES: [&str; 7] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
    "gripper",
];
/// Rows of the padded `bowls` tensor (= [`mpn_sim::MAX_BOWLS`]).
pub const BOWL_ROWS: usize = mpn_sim::MAX_BOWLS;
/// Columns of the `bowls` tensor: x, y, yaw, size, shape, colour.
pub const BOWL_COLS: usize = 6;

/// `U8 (n, H, W, 3)`: camera images, row-major RGB.
pub const IMAGES: &str = "images";
/// `F32 (n, T, 7)`: demonstrations, six joint angles (radians) and the gripper.
pub const JOINTS: &str = "joints";
/// `F32 (n, 6)`: the arm's start configuration.
pub const START_JOINTS: &str = "start_joints";
/// `F32 (n, 3)`: x, y, yaw of the target bowl.
pub const TARGET: &str = "target";
/// `U8 (n, 3)`: size, shape, colour index of the target bowl.
pub const TARGET_KIND: &str = "target_kind";
/// `U8 (n)`: index of the target among the scene's bowls.
pub const TARGET_INDEX: &str = "target_index";
/// `F32 (n, BOWL_ROWS, BOWL_COLS)`: every bowl, padded.
pub const BOWLS: &str = "bowls";
/// `U8 (n)`: bowls in the scene.
pub const BOWL_COUNT: &str = "bowl_count";
/// `U8 (n)`: condition code ([`crate::condition_code`]).
pub const CONDITION: &str = "condition";
/// `I64 (n)`: global episode index.
pub const EPISODE: &str = "episode";
/// `U8 (n)`: split code ([`crate::DataSplit::code`]).
pub const SPLIT: &str = "split";
/// `U64 (n)`: the seed the scene was sampled from.
pub const SCENE_SEED: &str = "scene_seed";
/// `U8 (n)`: failed scene samples before the episode's scene (saturating at 255).
pub const RESAMPLED: &str = "resampled";

/// Dtype and per-episode shape of one tensor.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TensorSpec {
    /// safetensors dtype name (`U8`, `F32`, `I64`, `U64`).
    pub dtype: String,
    /// Shape without the leading episode dimension.
    pub shape: Vec<usize>,
}

/// The tensors of every shard: name → (dtype, per-episode shape).
pub fn tensor_specs(cfg: &DatasetConfig) -> BTreeMap<String, TensorSpec> {
    let (h, w) = (cfg.camera.height as usize, cfg.camera.width as usize);
    let t = cfg.demo.steps;
    let spec = |dtype: &str, shape: &[usize]| TensorSpec {
        dtype: dtype.to_string(),
        shape: shape.to_vec(),
    };
    [
        (IMAGES, spec("U8", &[h, w, 3])),
        (JOINTS, spec("F32", &[t, DOF_NAMES.len()])),
        (START_JOINTS, spec("F32", &[6])),
        (TARGET, spec("F32", &[3])),
        (TARGET_KIND, spec("U8", &[3])),
        (TARGET_INDEX, spec("U8", &[])),
        (BOWLS, spec("F32", &[BOWL_ROWS, BOWL_COLS])),
        (BOWL_COUNT, spec("U8", &[])),
        (CONDITION, spec("U8", &[])),
        (EPISODE, spec("I64", &[])),
        (SPLIT, spec("U8", &[])),
        (SCENE_SEED, spec("U64", &[])),
        (RESAMPLED, spec("U8", &[])),
    ]
    .into_iter()
    .map(|(n, s)| (n.to_string(), s))
    .collect()
}
