//! Loading a trained MPN from a run or checkpoint directory as a [`Policy`].
//!
//! A checkpoint directory holds `config.json` ([`RunConfig`]) and `model.safetensors`.
//! The frozen word vectors are not in the checkpoint: `config.json` names their source and
//! the tokenizer fingerprint, and loading refuses different vectors.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mpn_sim::CameraConfig;

use mpn_eval::{Action, EvalError, Observation, Policy, WordCorrection};
use mpn_lang::Encoding;

use crate::calibration::Calibration;
use crate::config::RunConfig;
use crate::model::{Mpn, MpnInput, DOFS};
use crate::run::{load_weights, named_vars, read_json};
use crate::vocab::Language;
use crate::{Result, TrainError};

/// A trained MPN, ready to act.
pub struct MpnPolicy {
    cfg: RunConfig,
    model: Mpn,
    language: Language,
    dir: PathBuf,
    device: Device,
    calibration: Option<Calibration>,
}

impl MpnPolicy {
    /// Loads `dir/config.json` and `dir/model.safetensors` onto the CPU. Errors name the
    /// file and, for weights that do not fit the config, the tensor.
    pub fn load(dir: &Path) -> Result<Self> {
        Self::load_on(dir, &Device::Cpu)
    }

    /// [`MpnPolicy::load`] with the network on `device`.
    pub fn load_on(dir: &Path, device: &Device) -> Result<Self> {
        let config_path = dir.join("config.json");
        if !config_path.exists() {
            return Err(TrainError::Io {
                path: config_path,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no checkpoint here (config.json missing)",
                ),
            });
        }
        let cfg: RunConfig = read_json(&config_path)?;
        cfg.validate(&config_path)?;
        let language = Language::load(&cfg.language)?;
        let embeddings = language.embeddings()?.to_device(device)?;
        // The weights are checked against the config through a VarMap (every error names the
        // tensor), then the network is built again on plain tensors: candle records an
        // autograd graph for every op on a Var, which would keep each pass's intermediates
        // alive until its output is dropped, and inference wants no gradients.
        let vars = VarMap::new();
        Mpn::new(
            &cfg.model,
            embeddings.clone(),
            VarBuilder::from_varmap(&vars, DType::F32, device),
        )?;
        load_weights(&vars, &dir.join("model.safetensors"))?;
        let weights: HashMap<String, Tensor> = named_vars(&vars)
            .into_iter()
            .map(|(name, v)| (name, v.as_tensor().detach()))
            .collect();
        let vb = VarBuilder::from_tensors(weights, DType::F32, device);
        let model = Mpn::new(&cfg.model, embeddings, vb)?;
        let calibration = crate::calibration::load(dir)?;
        Ok(Self {
            cfg,
            model,
            language,
            dir: dir.to_path_buf(),
            device: device.clone(),
            calibration,
        })
    }

    /// The run configuration.
    pub fn config(&self) -> &RunConfig {
        &self.cfg
    }

    /// The directory it was loaded from.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The camera of the training data (the policy only understands images from it).
    pub fn camera(&self) -> CameraConfig {
        self.cfg.camera.clone()
    }

    /// The calibrated goal-spread threshold (`calibration.json`), if the checkpoint has one.
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }

    /// The language side: tokenizer, word vectors, lexicon.
    pub fn language(&self) -> &Language {
        &self.language
    }

    /// The network (for tests and tools that need raw outputs).
    pub fn model(&self) -> &Mpn {
        &self.model
    }

    /// Builds the network input for a batch of observations; also returns each sentence's
    /// encoding (unknown, corrected and dropped words).
    pub fn input(&self, obs: &[Observation<'_>]) -> Result<(MpnInput, Vec<Encoding>)> {
        let dev = self.device.clone();
        let (h, w) = self.image_size();
        for (i, o) in obs.iter().enumerate() {
            if o.image.len() != h * w * 3 {
                return Err(TrainError::InvalidArgument {
                    what: "observation.image",
                    message: format!(
                        "observation {i}: {} bytes, expected {h}×{w}×3",
                        o.image.len()
                    ),
                });
            }
        }
        let images: Vec<&[u8]> = obs.iter().map(|o| o.image).collect();
        let images =
            mpn_vision::normalize_batch_hwc_u8(&images, h, w, 3, &Default::default(), &dev)?;
        let mut tokens = Vec::new();
        let mut unknown = Vec::new();
        for o in obs {
            let enc = self.language.encode(o.sentence)?;
            tokens.extend_from_slice(&enc.ids);
            unknown.push(enc);
        }
        let l = self.language.sentence_len();
        let mut start = Vec::with_capacity(obs.len() * DOFS);
        for o in obs {
            start.extend(o.start_joints.iter().map(|&q| q as f32));
            start.push(1.0); // the gripper starts closed on the cube
        }
        let start = Tensor::from_vec(start, (obs.len(), DOFS), &dev)?;
        Ok((
            MpnInput {
                images,
                tokens: Tensor::from_vec(tokens, (obs.len(), l), &dev)?,
                start: self.cfg.joint_norm.normalize(&start)?,
            },
            unknown,
        ))
    }

    fn goals_of(&self, goal: &Tensor) -> Result<Vec<[f32; DOFS]>> {
        let g = self.cfg.joint_norm.denormalize(goal)?.to_vec2::<f32>()?;
        Ok(g.into_iter()
            .map(|r| std::array::from_fn(|j| r[j]))
            .collect())
    }
}

impl MpnPolicy {
    /// Deterministic actions (dropout off), one per observation ([`Policy::act`] with this
    /// crate's error type).
    pub fn actions(&self, obs: &[Observation<'_>]) -> Result<Vec<Action>> {
        if obs.is_empty() {
            return Ok(Vec::new());
        }
        let (input, unknown) = self.input(obs)?;
        let out = self.model.forward_t(&input, false)?;
        let traj = self
            .cfg
            .joint_norm
            .denormalize(&out.trajectory)?
            .to_vec3::<f32>()?;
        let goals = self.goals_of(&out.goal)?;
        Ok(traj
            .into_iter()
            .zip(goals)
            .zip(unknown)
            .map(|((t, goal), enc)| Action {
                trajectory: t
                    .into_iter()
                    .map(|r| std::array::from_fn(|j| r[j]))
                    .collect(),
                dt: self.cfg.model.dmp.dt,
                goal,
                unknown_words: enc.unknown_words,
                corrected_words: enc
                    .corrections
                    .into_iter()
                    .map(|c| WordCorrection {
                        from: c.from,
                        to: c.to,
                    })
                    .collect(),
                dropped_words: enc.dropped_words,
            })
            .collect())
    }

    /// Goals of `passes` MC-dropout passes per observation ([`Policy::sample_goals`] with
    /// this crate's error type). The passes run batched: up to [`MC_ROWS`] rows per forward
    /// pass, the observations stacked once per pass, and every (observation, pass) row draws
    /// its masks from a stream of its own, seeded from the observation's content and the
    /// pass number. So an observation's samples do not depend on the other observations of
    /// the call, on its position among them or on how the passes are batched: sharded
    /// evaluations merge to the unsharded result.
    pub fn mc_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> Result<Vec<Vec<[f32; DOFS]>>> {
        let mut out = vec![Vec::with_capacity(passes); obs.len()];
        if obs.is_empty() || passes == 0 {
            return Ok(out);
        }
        let (input, _) = self.input(obs)?;
        let b = obs.len();
        let keys: Vec<u64> = obs.iter().map(observation_key).collect();
        let per_call = (MC_ROWS / b).clamp(1, passes);
        let mut first = 0;
        while first < passes {
            let n = per_call.min(passes - first);
            let seeds: Vec<u64> = (first..first + n)
                .flat_map(|k| keys.iter().map(move |&key| mc_seed(key, k)))
                .collect();
            self.model.reseed_groups(&seeds);
            let rows: Vec<u32> = (0..n).flat_map(|_| 0..b as u32).collect();
            let rows = Tensor::from_vec(rows, n * b, &self.device)?;
            let goal = self.model.goal_stacked_t(&input, &rows)?;
            for (r, g) in self.goals_of(&goal)?.into_iter().enumerate() {
                out[r % b].push(g);
            }
            first += n;
        }
        Ok(out)
    }
}

/// Most stacked rows (observations × passes) per batched MC-dropout forward pass.
pub const MC_ROWS: usize = 256;

/// A 64-bit digest of an observation (image, sentence, start configuration at f32): FNV-1a,
/// fixed across platforms and runs.
fn observation_key(o: &Observation<'_>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat(o.image);
    eat(&[0xff]);
    eat(o.sentence.as_bytes());
    // At f32, the precision observations reach a Python policy with (`obs["joints"]`), so a
    // policy that hands them back to this one gets the same masks as the native path.
    for q in o.start_joints {
        eat(&(q as f32).to_le_bytes());
    }
    h
}

/// The dropout stream seed of MC pass `k` of the observation with digest `key`.
fn mc_seed(key: u64, k: usize) -> u64 {
    let z = key ^ 0x4D43_5F44_524F_5055 ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    // splitmix64 finalizer: nearby keys and pass numbers give unrelated streams.
    let z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Policy for MpnPolicy {
    fn image_size(&self) -> (usize, usize) {
        (
            self.cfg.camera.height as usize,
            self.cfg.camera.width as usize,
        )
    }

    fn spread_threshold(&self) -> Option<f64> {
        self.calibration.as_ref().map(|c| c.goal_std_threshold)
    }

    fn act(&self, obs: &[Observation<'_>]) -> mpn_eval::Result<Vec<Action>> {
        self.actions(obs).map_err(EvalError::policy)
    }

    fn sample_goals(
        &self,
        obs: &[Observation<'_>],
        passes: usize,
    ) -> mpn_eval::Result<Vec<Vec<[f32; 7]>>> {
        self.mc_goals(obs, passes).map_err(EvalError::policy)
    }
}
