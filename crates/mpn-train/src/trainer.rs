//! The training loop: batches → MPN → rollout → loss → AdamW, with per-epoch crash-safe
//! checkpoints ([`crate::run`]), exact resume, validation, divergence and plateau
//! detection.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use mpn_data::Progress;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batch::make_batch_with_invalid;
use crate::config::RunConfig;
use crate::data::{DataRef, SplitData};
use crate::landing::LandingFk;
use crate::loss::{evaluate_loss, loss};
use crate::metrics::{append_metrics, loss_curve, truncate_metrics, EpochMetrics};
use crate::model::{JointNorm, Mpn};
use crate::optim::{lr_at, AdamW};
use crate::run::{
    load_tensors, load_weights, named_vars, read_json, save_tensors_atomic, save_weights,
    seed_init, write_json, EpochProgress, RunDir, TrainerState,
};
use crate::{Result, TrainError};

/// How a training run ended.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainSummary {
    /// Epochs completed in total (across resumes).
    pub epochs: usize,
    /// Optimizer steps in total.
    pub steps: u64,
    /// Best validation loss and its epoch.
    pub best_val_loss: f64,
    /// Epoch of the best validation loss.
    pub best_epoch: usize,
    /// Why training stopped early, if it did.
    pub stopped_early: Option<String>,
    /// Mean training throughput of this invocation, samples/s.
    pub samples_per_s: f64,
}

/// Options of one invocation.
pub struct TrainOptions<'a> {
    /// The run directory.
    pub out: &'a Path,
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// Frozen word vectors (vocab, l_w).
    pub embeddings: Tensor,
    /// Where step counts, the running loss and the per-epoch lines go
    /// ([`mpn_data::NoProgress`] for none).
    pub progress: &'a dyn Progress,
    /// Called after every optimizer step with (step, loss): used by tests and the CLI.
    pub on_step: Option<&'a mut dyn FnMut(u64, f64)>,
    /// Stop after this many epochs in this invocation (time-sliced training; resume later
    /// with the same config and get exactly the uninterrupted run).
    pub max_epochs_now: Option<usize>,
}

/// Trains (or resumes) a run on the CPU.
pub fn train(
    cfg: &RunConfig,
    train_split: &SplitData,
    val_split: &SplitData,
    data: Option<DataRef>,
    opts: TrainOptions<'_>,
) -> Result<TrainSummary> {
    train_on(cfg, train_split, val_split, data, opts, &Device::Cpu)
}

/// Trains (or resumes) a run with the model, optimizer state and batches on `device`.
/// Checkpoints are device-independent: a run trained on one device resumes on another.
pub fn train_on(
    cfg: &RunConfig,
    train_split: &SplitData,
    val_split: &SplitData,
    data: Option<DataRef>,
    mut opts: TrainOptions<'_>,
    device: &Device,
) -> Result<TrainSummary> {
    if train_split.is_empty() || val_split.is_empty() {
        return Err(TrainError::InvalidArgument {
            what: "data",
            message: format!(
                "need training and validation episodes (got {} and {})",
                train_split.len(),
                val_split.len()
            ),
        });
    }
    let mut run = Run::open(cfg, train_split, data, &opts, device)?;
    let p = &run.cfg.train.clone();
    let n = train_split.len();
    let steps_per_epoch = n.div_ceil(p.batch_size) as u64;
    let total_steps = steps_per_epoch * p.epochs as u64;
    let bar = opts.progress;
    bar.set_length(total_steps);
    bar.set_position(run.state.step);
    let mut clock = Throughput {
        start: Instant::now(),
        trained: 0,
    };
    let mut stopped_early = None;
    let first_epoch = run.state.epoch;
    while run.state.epoch < p.epochs {
        if opts
            .max_epochs_now
            .is_some_and(|m| run.state.epoch - first_epoch >= m)
        {
            break;
        }
        let sums = run.train_epoch(train_split, total_steps, &mut opts, &mut clock)?;
        let t_val = Instant::now();
        let (val_loss, val_traj, val_goal) = evaluate_loss(
            &run.model,
            val_split,
            &run.norm,
            p,
            &run.device,
            run.landing.as_ref(),
        )?;
        let epoch = run.state.epoch + 1;
        run.state.epoch = epoch;
        let improved = val_loss < run.state.best_val_loss;
        if improved {
            run.state.best_val_loss = val_loss;
            run.state.best_epoch = epoch;
        }
        let m = EpochMetrics {
            epoch,
            step: run.state.step,
            train_loss: sums.loss / sums.count as f64,
            train_trajectory: sums.trajectory / sums.count as f64,
            train_invalid: sums.invalid / sums.count as f64,
            train_landing_cm2: sums.landing / sums.count as f64,
            train_release_cm2: sums.release / sums.count as f64,
            val_loss,
            val_trajectory: val_traj,
            val_goal,
            lr: lr_at(
                run.state.step.saturating_sub(1),
                total_steps,
                p.warmup_steps,
                p.lr,
                p.final_lr_fraction,
            ),
            samples_per_s: sums.count as f64 / sums.wall_s.max(1e-9),
            wall_s: sums.wall_s + t_val.elapsed().as_secs_f64(),
        };
        run.checkpoint(&m, improved)?;
        let inv = if p.invalid_per_batch > 0 {
            format!(" invalid hinge {:.5}", m.train_invalid)
        } else {
            String::new()
        };
        bar.println(&format!(
            "epoch {epoch}: train {:.5} val {:.5} (traj {:.5}, goal {:.5}){inv} {:.0} samples/s",
            m.train_loss, m.val_loss, m.val_trajectory, m.val_goal, m.samples_per_s
        ));
        if !val_loss.is_finite() {
            return Err(TrainError::NotConverging(format!(
                "validation loss became {val_loss} at epoch {epoch}; the best checkpoint is {} (epoch {})",
                run.dir.best_model().display(),
                run.state.best_epoch
            )));
        }
        if p.patience > 0 && epoch - run.state.best_epoch >= p.patience {
            let why = format!(
                "validation loss has not improved for {} epochs (best {:.5} at epoch {})",
                p.patience, run.state.best_val_loss, run.state.best_epoch
            );
            bar.println(&why);
            stopped_early = Some(why);
            break;
        }
    }
    let _ = loss_curve(&run.dir.metrics(), &run.dir.root.join("loss.png"));
    Ok(TrainSummary {
        epochs: run.state.epoch,
        steps: run.state.step,
        best_val_loss: run.state.best_val_loss,
        best_epoch: run.state.best_epoch,
        stopped_early,
        samples_per_s: clock.trained as f64 / clock.start.elapsed().as_secs_f64().max(1e-9),
    })
}

/// Samples trained by this invocation, for the running throughput.
struct Throughput {
    start: Instant,
    trained: usize,
}

/// An open run: its directory, config, model, optimizer and resume state.
struct Run {
    _lock: mpn_data::lock::DirLock,
    /// Forward kinematics for the landing and release terms (when either weight is > 0).
    landing: Option<LandingFk>,
    dir: RunDir,
    cfg: RunConfig,
    norm: JointNorm,
    device: Device,
    vm: VarMap,
    model: Mpn,
    vars: BTreeMap<String, candle_core::Var>,
    opt: AdamW,
    state: TrainerState,
}

impl Run {
    /// Creates the run directory (or reopens it with `opts.resume`), writes `config.json`
    /// and builds the seeded model and optimizer, loading the checkpoint when resuming.
    fn open(
        cfg: &RunConfig,
        train_split: &SplitData,
        data: Option<DataRef>,
        opts: &TrainOptions<'_>,
        device: &Device,
    ) -> Result<Run> {
        let dir = RunDir {
            root: opts.out.to_path_buf(),
        };
        // One writer per run directory; with the lock held, temporaries of a writer that
        // was killed mid-write can go.
        let lock = mpn_data::lock::DirLock::acquire(&dir.root)?;
        mpn_data::atomic::remove_stale_temps(&dir.root)?;
        mpn_data::atomic::remove_stale_temps(&dir.root.join("best"))?;
        std::fs::create_dir_all(dir.root.join("best")).map_err(|e| TrainError::io(&dir.root, e))?;
        // Config: fixed at the first invocation; a resume must match it.
        let mut cfg = cfg.clone();
        let (state, norm) = if opts.resume && dir.state().exists() {
            let saved: RunConfig = read_json(&dir.config())?;
            if saved.model != cfg.model {
                return Err(TrainError::Refused {
                    path: dir.config(),
                    message: "the model config differs from the run being resumed".into(),
                });
            }
            let state: TrainerState = read_json(&dir.state())?;
            (Some(state), saved.joint_norm.clone())
        } else {
            if dir.config().exists() && !opts.resume {
                return Err(TrainError::Refused {
                    path: dir.root.clone(),
                    message:
                        "holds a run already: pass --resume to continue it, or choose another --out"
                            .into(),
                });
            }
            (None, JointNorm::fit(&train_split.joints))
        };
        // Use the normalization exactly as `config.json` stores it, so a resumed run (which
        // reads it back) computes with bit-identical values.
        let norm: JointNorm = serde_json::to_string(&norm)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(norm);
        cfg.joint_norm = norm.clone();
        cfg.data = data;
        write_json(&dir.config(), &cfg)?;

        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, device);
        let model = Mpn::new(&cfg.model, opts.embeddings.to_device(device)?, vb)?;
        seed_init(&vm, cfg.train.seed)?;
        let vars = named_vars(&vm);
        let mut opt = AdamW::new(&vars, cfg.train.adamw.clone())?;
        let state = match state {
            Some(s) => {
                load_weights(&vm, &dir.model())?;
                let tensors: BTreeMap<String, Tensor> = load_tensors(&dir.optimizer(), device)?
                    .into_iter()
                    .collect();
                opt.load_state(&tensors, s.step, &dir.optimizer())?;
                truncate_metrics(&dir.metrics(), s.epoch)?;
                s
            }
            None => {
                let _ = std::fs::remove_file(dir.metrics());
                TrainerState {
                    epoch: 0,
                    step: 0,
                    best_val_loss: f64::INFINITY,
                    best_epoch: 0,
                    in_epoch: None,
                }
            }
        };
        let landing = if cfg.train.landing_loss_weight > 0.0 || cfg.train.release_loss_weight > 0.0
        {
            Some(LandingFk::new(&mpn_sim::Robot::ur5()?, &norm, device)?)
        } else {
            None
        };
        Ok(Run {
            _lock: lock,
            landing,
            dir,
            cfg,
            norm,
            device: device.clone(),
            vm,
            model,
            vars,
            opt,
            state,
        })
    }

    /// One pass over the training split in the epoch's seeded order.
    fn train_epoch(
        &mut self,
        train_split: &SplitData,
        total_steps: u64,
        opts: &mut TrainOptions<'_>,
        clock: &mut Throughput,
    ) -> Result<EpochProgress> {
        let (seed, batch_size) = (self.cfg.train.seed, self.cfg.train.batch_size);
        let epoch = self.state.epoch + 1;
        let mut order: Vec<usize> = (0..train_split.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(
            seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        ));
        // A run interrupted mid-epoch continues after its last trained batch.
        let mut sums = self.state.in_epoch.take().unwrap_or_default();
        let t0 = Instant::now() - std::time::Duration::from_secs_f64(sums.wall_s.max(0.0));
        for chunk in order.chunks(batch_size).skip(sums.batches) {
            let value = self.step(train_split, chunk, total_steps, &mut sums)?;
            sums.batches += 1;
            sums.wall_s = t0.elapsed().as_secs_f64();
            clock.trained += chunk.len();
            if let Some(cb) = opts.on_step.as_mut() {
                cb(self.state.step, value);
            }
            opts.progress.set_position(self.state.step);
            opts.progress.set_message(format!(
                "epoch {epoch} loss {:.4} {:.0} samples/s",
                sums.loss / sums.count as f64,
                clock.trained as f64 / clock.start.elapsed().as_secs_f64()
            ));
            let last = sums.batches * batch_size >= train_split.len();
            if opts.progress.stop_requested() && !last {
                return Err(self.interrupt(sums));
            }
        }
        Ok(sums)
    }

    /// One optimizer step on the episodes `chunk`; returns the batch's total loss.
    fn step(
        &mut self,
        data: &SplitData,
        chunk: &[usize],
        total_steps: u64,
        sums: &mut EpochProgress,
    ) -> Result<f64> {
        let p = &self.cfg.train;
        // Every dropout mask comes from the model's seeded stream: reseed it per step from
        // (seed, step) so a resumed run draws exactly what the uninterrupted run would have.
        let step_seed = p
            .seed
            .wrapping_add(self.state.step.wrapping_mul(0x2545_F491_4F6C_DD1D));
        self.model.reseed(step_seed);
        let batch =
            make_batch_with_invalid(data, chunk, p.invalid_per_batch, &self.norm, &self.device)?;
        let terms = loss(&self.model, &batch, p, true, self.landing.as_ref())?;
        let value = terms.total.to_scalar::<f32>()? as f64;
        if !value.is_finite() {
            return Err(TrainError::NotConverging(format!(
                "loss became {value} at step {} (epoch {}); the last good checkpoint is {} (epoch {})",
                self.state.step + 1,
                self.state.epoch + 1,
                self.dir.model().display(),
                self.state.epoch
            )));
        }
        let mut grads = terms.total.backward()?;
        let lr = lr_at(
            self.state.step,
            total_steps,
            p.warmup_steps,
            p.lr,
            p.final_lr_fraction,
        );
        self.opt
            .clip_and_step(&self.vars, &mut grads, p.grad_clip, lr)?;
        self.state.step += 1;
        let w = chunk.len() as f64;
        sums.loss += value * w;
        sums.trajectory += terms.trajectory * w;
        sums.invalid += terms.invalid * w;
        sums.landing += terms.landing * w;
        sums.release += terms.release * w;
        sums.count += chunk.len();
        Ok(value)
    }

    /// Writes the mid-epoch checkpoint of a requested stop (weights, optimizer, and the
    /// state with the epoch's progress) and returns the error that reports it.
    fn interrupt(&mut self, sums: EpochProgress) -> TrainError {
        let epoch = self.state.epoch + 1;
        let step = self.state.step;
        self.state.in_epoch = Some(sums);
        let saved = save_weights(&self.vm, &self.dir.model())
            .and_then(|_| {
                let (moments, _) = self.opt.state();
                save_tensors_atomic(&self.dir.optimizer(), &moments.into_iter().collect())
            })
            .and_then(|_| write_json(&self.dir.state(), &self.state));
        match saved {
            Ok(()) => TrainError::Interrupted {
                epoch,
                step,
                dir: self.dir.root.clone(),
            },
            Err(e) => e,
        }
    }

    /// Writes the end-of-epoch checkpoint: weights and optimizer first, then the metrics
    /// line and the state that points at them.
    fn checkpoint(&mut self, m: &EpochMetrics, improved: bool) -> Result<()> {
        save_weights(&self.vm, &self.dir.model())?;
        if improved {
            save_weights(&self.vm, &self.dir.best_model())?;
            write_json(&self.dir.root.join("best").join("config.json"), &self.cfg)?;
        }
        let (moments, step) = self.opt.state();
        save_tensors_atomic(&self.dir.optimizer(), &moments.into_iter().collect())?;
        debug_assert_eq!(step, self.state.step);
        append_metrics(&self.dir.metrics(), m)?;
        write_json(&self.dir.state(), &self.state)
    }
}
