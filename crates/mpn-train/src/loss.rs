//! The training objective: the fused DMP rollout + trajectory MSE, the goal term and the
//! outlier-exposure hinge, and the validation loss.

use candle_core::{Device, Tensor};

use crate::batch::{make_batch, Batch};
use crate::config::TrainParams;
use crate::data::SplitData;
use crate::landing::LandingFk;
use crate::model::{JointNorm, Mpn, MpnInput, DOFS};
use crate::Result;

/// The outlier-exposure hinge on `2k` predicted goals (normalized space) of `k` invalid
/// observations seen twice with independent dropout masks (rows `i` and `k + i`):
/// `mean_i max(0, m² − d_i²)`, `d_i²` the mean squared difference of the six joint goals
/// between the two passes. Zero once every pair is `m` apart (RMS), so it only asks the
/// network to be unsure of invalid commands, not how.
pub fn invalid_spread_hinge(goals: &Tensor, margin: f64) -> Result<Tensor> {
    let k = goals.dims()[0] / 2;
    let a = goals.narrow(0, 0, k)?.narrow(1, 0, DOFS - 1)?;
    let b = goals.narrow(0, k, k)?.narrow(1, 0, DOFS - 1)?;
    let d2 = (a - b)?.sqr()?.mean(1)?;
    Ok(d2.neg()?.affine(1.0, margin * margin)?.relu()?.mean_all()?)
}

/// Loss terms of one batch.
pub struct LossTerms {
    /// The total (what is minimized).
    pub total: Tensor,
    /// Trajectory MSE (normalized space, DOF-weighted).
    pub trajectory: f64,
    /// Goal MSE.
    pub goal: f64,
    /// Outlier-exposure hinge ([`invalid_spread_hinge`], before its weight; 0 without).
    pub invalid: f64,
    /// Landing term: mean squared TCP distance of the predicted and demonstrated goals,
    /// cm² ([`LandingFk::landing_mse_cm2`], before its weight; 0 without).
    pub landing: f64,
    /// Release term: mean squared TCP distance of the predicted and demonstrated
    /// trajectories over the demonstration's open-gripper samples, cm²
    /// ([`LandingFk::release_mse_cm2`],
    /// before its weight; 0 without).
    pub release: f64,
}

/// Forward pass and loss.
///
/// The trajectory term goes through [`mpn_dmp::Dmp::rollout_mse`], the fused rollout +
/// trajectory MSE (one autograd node, gradients of the DMP inputs computed directly); it
/// equals `trajectory_mse(forward_t(..).trajectory, target)` to float rounding (see the
/// `fused_loss_matches_the_unfused_rollout` test).
///
/// With outlier-exposure rows ([`Batch::invalid`]) they go through the same forward pass
/// (one batch, independent dropout masks per row) and [`invalid_spread_hinge`] ×
/// `invalid_weight` is added; with `train = false` (validation) they are ignored. With
/// `landing` the landing and release terms × their weights are added (each when its
/// weight is > 0).
pub fn loss(
    model: &Mpn,
    batch: &Batch,
    p: &TrainParams,
    train: bool,
    landing: Option<&LandingFk>,
) -> Result<LossTerms> {
    let invalid = batch.invalid.as_ref().filter(|_| train);
    let (weights, goal_pred, invalid_goals) = match invalid {
        None => {
            let (w, g) = model.params_t(&batch.input, train)?;
            (w, g, None)
        }
        Some(inv) => {
            let b = batch.input.images.dims()[0];
            let n = inv.images.dims()[0];
            let all = MpnInput {
                images: Tensor::cat(&[&batch.input.images, &inv.images], 0)?,
                tokens: Tensor::cat(&[&batch.input.tokens, &inv.tokens], 0)?,
                start: Tensor::cat(&[&batch.input.start, &inv.start], 0)?,
            };
            let (w, g) = model.params_t(&all, train)?;
            (
                w.narrow(0, 0, b)?.contiguous()?,
                g.narrow(0, 0, b)?.contiguous()?,
                Some(g.narrow(0, b, n)?),
            )
        }
    };
    let params = mpn_dmp::DmpParams::new(batch.input.start.clone(), goal_pred.clone(), weights);
    let traj = model
        .dmp()
        .rollout_mse(&params, &batch.target, Some(&p.dof_weights))?;
    let mut terms = goal_and_total(traj, &goal_pred, batch, p, landing)?;
    if let Some(fk) = landing.filter(|_| p.release_loss_weight > 0.0) {
        // The fused MSE yields no trajectory; the rollout is rerun for this term only.
        let pred = model.dmp().rollout(&params)?;
        if let Some(r) = fk.release_mse_cm2(&pred, &batch.target)? {
            terms.release = r.to_scalar::<f32>()? as f64;
            terms.total = (&terms.total + (r * p.release_loss_weight)?)?;
        }
    }
    if let Some(g) = invalid_goals {
        let hinge = invalid_spread_hinge(&g, p.invalid_margin)?;
        terms.invalid = hinge.to_scalar::<f32>()? as f64;
        terms.total = (&terms.total + (hinge * p.invalid_weight)?)?;
    }
    Ok(terms)
}

/// Adds the goal term to a trajectory term.
fn goal_and_total(
    traj: Tensor,
    goal_pred: &Tensor,
    batch: &Batch,
    p: &TrainParams,
    landing: Option<&LandingFk>,
) -> Result<LossTerms> {
    let t = batch.target.dims()[1];
    let last = batch.target.narrow(1, t - 1, 1)?.squeeze(1)?;
    let goal = mpn_dmp::trajectory_mse(goal_pred, &last, Some(&p.dof_weights))?;
    let mut total = (&traj + (&goal * p.goal_loss_weight)?)?;
    let mut landing_cm2 = 0.0;
    if let Some(fk) = landing.filter(|_| p.landing_loss_weight > 0.0) {
        let l = fk.landing_mse_cm2(goal_pred, &last)?;
        landing_cm2 = l.to_scalar::<f32>()? as f64;
        total = (&total + (l * p.landing_loss_weight)?)?;
    }
    Ok(LossTerms {
        trajectory: traj.to_scalar::<f32>()? as f64,
        goal: goal.to_scalar::<f32>()? as f64,
        invalid: 0.0,
        landing: landing_cm2,
        release: 0.0,
        total,
    })
}

/// Mean validation loss terms with dropout off: (total, trajectory, goal).
pub fn evaluate_loss(
    model: &Mpn,
    data: &SplitData,
    norm: &JointNorm,
    p: &TrainParams,
    dev: &Device,
    landing: Option<&LandingFk>,
) -> Result<(f64, f64, f64)> {
    let idx: Vec<usize> = (0..data.len()).collect();
    let (mut tot, mut traj, mut goal) = (0.0, 0.0, 0.0);
    for chunk in idx.chunks(p.batch_size.max(1)) {
        let batch = make_batch(data, chunk, norm, dev)?;
        let t = loss(model, &batch, p, false, landing)?;
        let w = chunk.len() as f64;
        tot += t.total.to_scalar::<f32>()? as f64 * w;
        traj += t.trajectory * w;
        goal += t.goal * w;
    }
    let n = data.len() as f64;
    Ok((tot / n, traj / n, goal / n))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use candle_core::DType;
    use candle_nn::{VarBuilder, VarMap};

    use super::*;
    use crate::config::RunConfig;
    use crate::run::{named_vars, seed_init};
    use crate::vocab::Language;

    /// The unfused reference: full forward pass, then the trajectory MSE.
    fn unfused_loss(model: &Mpn, batch: &Batch, p: &TrainParams) -> Result<LossTerms> {
        let out = model.forward_t(&batch.input, true)?;
        let traj = mpn_dmp::trajectory_mse(&out.trajectory, &batch.target, Some(&p.dof_weights))?;
        goal_and_total(traj, &out.goal, batch, p, None)
    }

    #[test]
    fn fused_loss_matches_the_unfused_rollout() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/configs/tiny.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let mut cfg = RunConfig::from_toml(&text, &path, &[]).unwrap();
        // Unequal DOF weights, so a mix-up of the DOF axis cannot go unnoticed.
        cfg.train.dof_weights = [1.0, 0.5, 2.0, 1.5, 0.25, 1.0, 3.0];
        let dev = Device::Cpu;
        let language = Language::load(&cfg.language).unwrap();
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let model = Mpn::new(&cfg.model, language.embeddings().unwrap(), vb).unwrap();
        seed_init(&vm, 3).unwrap();
        let (b, v) = (5, &cfg.model.vision);
        let t = cfg.model.dmp.steps;
        // Deterministic pseudo-random values in [-1, 1).
        let noise = |n: usize, seed: u32| -> Vec<f32> {
            (0..n as u32)
                .map(|i| {
                    let h = (i ^ seed).wrapping_mul(0x9E37_79B9).rotate_left(13);
                    (h.wrapping_mul(0x85EB_CA6B) >> 8) as f32 / (1u32 << 23) as f32 - 1.0
                })
                .collect()
        };
        let target = Tensor::from_vec(noise(b * t * DOFS, 1), (b, t, DOFS), &dev).unwrap();
        let batch = Batch {
            input: MpnInput {
                images: Tensor::from_vec(
                    noise(b * 3 * v.image_height * v.image_width, 2),
                    (b, 3, v.image_height, v.image_width),
                    &dev,
                )
                .unwrap(),
                tokens: Tensor::ones((b, cfg.model.language.sentence_len), DType::U32, &dev)
                    .unwrap(),
                start: target.narrow(1, 0, 1).unwrap().squeeze(1).unwrap(),
            },
            target,
            invalid: None,
        };
        // Same dropout masks for both passes.
        model.reseed(11);
        let fused = loss(&model, &batch, &cfg.train, true, None).unwrap();
        model.reseed(11);
        let plain = unfused_loss(&model, &batch, &cfg.train).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs().max(1e-3);
        assert!(fused.trajectory > 0.0);
        assert!(
            close(fused.trajectory, plain.trajectory),
            "trajectory loss {} (fused) vs {} (unfused)",
            fused.trajectory,
            plain.trajectory
        );
        assert_eq!(fused.goal, plain.goal);
        let (gf, gp) = (
            fused.total.backward().unwrap(),
            plain.total.backward().unwrap(),
        );
        let vars = named_vars(&vm);
        assert!(!vars.is_empty());
        for (name, var) in vars {
            let (a, b) = match (gf.get(var.as_tensor()), gp.get(var.as_tensor())) {
                (Some(a), Some(b)) => (a, b),
                (None, None) => continue,
                (a, b) => panic!(
                    "{name}: gradient present fused {} unfused {}",
                    a.is_some(),
                    b.is_some()
                ),
            };
            let diff = (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            let scale = b
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(
                diff <= 1e-4 * scale.max(1e-6),
                "{name}: max gradient difference {diff} (scale {scale})"
            );
        }
    }
}
