//! Episodes as flat row-major arrays: what a reader returns and a training loader
//! turns into tensors.

use mpn_sim::{sample_scene, BowlKind, Color, Condition, Scene, Shape, Size};

use crate::instruct::Features;
use crate::schema::{BOWL_COLS, BOWL_ROWS};
use crate::{condition_from_code, DatasetConfig, Result};

/// Episodes as flat row-major arrays (what the training loader turns into tensors).
/// Row `i` of every field is episode `episodes[i]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeBatch {
    /// Episodes.
    pub n: usize,
    /// Image height.
    pub h: usize,
    /// Image width.
    pub w: usize,
    /// Trajectory samples per episode.
    pub t: usize,
    /// Sample period of `joints`, seconds.
    pub dt: f64,
    /// `n × h × w × 3` RGB bytes.
    pub images: Vec<u8>,
    /// `n × t × 7`: six joint angles (radians) and the gripper (1 closed … 0 open).
    pub joints: Vec<f32>,
    /// `n × 6`: the arm's start configuration (= `joints[i][0][..6]`).
    pub start_joints: Vec<f32>,
    /// `n × 3`: x, y (metres, base frame) and yaw (radians) of the target bowl.
    pub target: Vec<f32>,
    /// `n × 3`: size, shape and colour index of the target bowl.
    pub target_kind: Vec<u8>,
    /// `n`: index of the target among the episode's bowls.
    pub target_index: Vec<u8>,
    /// `n × 6 × 6`: x, y, yaw, size, shape, colour per bowl; rows past `bowl_count` are
    /// `0, 0, 0, -1, -1, -1`.
    pub bowls: Vec<f32>,
    /// `n`: bowls in the scene.
    pub bowl_count: Vec<u8>,
    /// `n`: 0 none, 1 colour, 2 size, 3 shape.
    pub conditions: Vec<u8>,
    /// `n`: 0 train, 1 validation.
    pub splits: Vec<u8>,
    /// `n`: global episode indices.
    pub episodes: Vec<u64>,
    /// `n`: the seed the scene was sampled from ([`mpn_sim::sample_scene`]).
    pub scene_seeds: Vec<u64>,
    /// `n`: failed scene samples before the episode's scene.
    pub resampled: Vec<u8>,
    /// `n` commands (train vocabulary).
    pub sentences: Vec<String>,
    /// `n`: the features each command names.
    pub features: Vec<Features>,
    /// `n`: template index of each command.
    pub templates: Vec<usize>,
    /// `n`: held-out-vocabulary commands (validation episodes only).
    pub held_out_sentences: Vec<Option<String>>,
}

impl EpisodeBatch {
    /// Image of row `i`, `h × w × 3` bytes.
    pub fn image(&self, i: usize) -> &[u8] {
        let s = self.h * self.w * 3;
        &self.images[i * s..(i + 1) * s]
    }

    /// Trajectory of row `i`, `t × 7` values.
    pub fn trajectory(&self, i: usize) -> &[f32] {
        let s = self.t * 7;
        &self.joints[i * s..(i + 1) * s]
    }

    /// Condition of row `i`.
    pub fn condition(&self, i: usize) -> Option<Condition> {
        condition_from_code(self.conditions[i]).flatten()
    }

    /// Bowl kinds of row `i`, in scene order.
    pub fn kinds(&self, i: usize) -> Vec<BowlKind> {
        (0..self.bowl_count[i] as usize)
            .map(|r| {
                let row = &self.bowls[(i * BOWL_ROWS + r) * BOWL_COLS..][..BOWL_COLS];
                BowlKind::new(
                    Size::ALL[row[3] as usize],
                    Shape::ALL[row[4] as usize],
                    Color::ALL[row[5] as usize],
                )
            })
            .collect()
    }

    /// The exact scene of row `i`, resampled from its seed with `cfg`'s scene spec.
    pub fn scene(&self, i: usize, cfg: &DatasetConfig) -> Result<Scene> {
        Ok(sample_scene(
            self.scene_seeds[i],
            &cfg.scene_spec(self.condition(i)),
        )?)
    }

    /// The rows `rows` (in that order) as a new batch.
    pub fn select(&self, rows: &[usize]) -> EpisodeBatch {
        fn pick<T: Clone>(v: &[T], rows: &[usize], width: usize) -> Vec<T> {
            let mut out = Vec::with_capacity(rows.len() * width);
            for &r in rows {
                out.extend_from_slice(&v[r * width..(r + 1) * width]);
            }
            out
        }
        EpisodeBatch {
            n: rows.len(),
            h: self.h,
            w: self.w,
            t: self.t,
            dt: self.dt,
            images: pick(&self.images, rows, self.h * self.w * 3),
            joints: pick(&self.joints, rows, self.t * 7),
            start_joints: pick(&self.start_joints, rows, 6),
            target: pick(&self.target, rows, 3),
            target_kind: pick(&self.target_kind, rows, 3),
            target_index: pick(&self.target_index, rows, 1),
            bowls: pick(&self.bowls, rows, BOWL_ROWS * BOWL_COLS),
            bowl_count: pick(&self.bowl_count, rows, 1),
            conditions: pick(&self.conditions, rows, 1),
            splits: pick(&self.splits, rows, 1),
            episodes: pick(&self.episodes, rows, 1),
            scene_seeds: pick(&self.scene_seeds, rows, 1),
            resampled: pick(&self.resampled, rows, 1),
            sentences: pick(&self.sentences, rows, 1),
            features: pick(&self.features, rows, 1),
            templates: pick(&self.templates, rows, 1),
            held_out_sentences: pick(&self.held_out_sentences, rows, 1),
        }
    }
}
