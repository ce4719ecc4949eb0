//! Where a joint configuration puts the tool: differentiable forward kinematics of the arm
//! on candle tensors, for a loss on the landing point of the predicted goal (the TCP
//! position the DMP converges to, where the cube is let go) rather than only on joint
//! angles, whose errors matter unequally at the tool (a shoulder radian moves it far more
//! than a wrist radian).
//!
//! Each joint is `T_k = T_{k−1} · O_k · R(a_k, q_k)` with the fixed origin `O_k` and the
//! rotation about the unit axis `a_k` written with Rodrigues' formula,
//! `R = I + sin q · K + (1 − cos q) · K²` (`K` the cross-product matrix of `a_k`), so the
//! whole chain is a few batched 4 × 4 products of differentiable tensors.

use candle_core::{DType, Device, Tensor};
use mpn_sim::Robot;
use nalgebra::Isometry3;

use crate::model::{JointNorm, DOFS};
use crate::Result;

/// The arm's kinematic chain as constant tensors.
pub struct LandingFk {
    /// Per joint: origin `O_k` (4, 4), `K` (4, 4) and `K²` (4, 4) padded to homogeneous
    /// form (zeros outside the 3 × 3 block).
    joints: Vec<(Tensor, Tensor, Tensor)>,
    /// The TCP offset in the last link's frame (4, 4).
    tcp: Tensor,
    /// `I` (4, 4).
    eye: Tensor,
    /// Joint normalization, to turn normalized goals into radians: mean and std (1, 6).
    mean: Tensor,
    std: Tensor,
    /// The gripper's raw release threshold 0.5 (1 closed … 0 open) in normalized units:
    /// a sample is open below it.
    open_below: f32,
}

fn iso_to_tensor(iso: &Isometry3<f64>, dev: &Device) -> Result<Tensor> {
    let m = iso.to_homogeneous();
    let v: Vec<f32> = (0..4)
        .flat_map(|r| (0..4).map(move |c| (r, c)))
        .map(|(r, c)| m[(r, c)] as f32)
        .collect();
    Ok(Tensor::from_vec(v, (4, 4), dev)?)
}

fn padded(m: [[f64; 3]; 3], dev: &Device) -> Result<Tensor> {
    let mut v = vec![0f32; 16];
    for r in 0..3 {
        for c in 0..3 {
            v[r * 4 + c] = m[r][c] as f32;
        }
    }
    Ok(Tensor::from_vec(v, (4, 4), dev)?)
}

impl LandingFk {
    /// The chain of `robot`, with `norm` to read normalized joint goals.
    pub fn new(robot: &Robot, norm: &JointNorm, dev: &Device) -> Result<Self> {
        let mut joints = Vec::new();
        for j in robot.joints() {
            let a = j.axis.into_inner();
            let k = [[0.0, -a.z, a.y], [a.z, 0.0, -a.x], [-a.y, a.x, 0.0]];
            let mut k2 = [[0.0; 3]; 3];
            for (r, row) in k2.iter_mut().enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    *v = (0..3).map(|i| k[r][i] * k[i][c]).sum();
                }
            }
            joints.push((
                iso_to_tensor(&j.origin, dev)?,
                padded(k, dev)?,
                padded(k2, dev)?,
            ));
        }
        let six = |v: &[f32; DOFS]| Tensor::from_vec(v[..6].to_vec(), (1, 6), dev);
        Ok(Self {
            joints,
            tcp: iso_to_tensor(&robot.tcp_offset(), dev)?,
            eye: Tensor::eye(4, DType::F32, dev)?,
            mean: six(&norm.mean)?,
            std: six(&norm.std)?,
            open_below: (0.5 - norm.mean[DOFS - 1]) / norm.std[DOFS - 1],
        })
    }

    /// TCP positions (B, 3), metres, of joint angles `q` (B, 6) in radians.
    pub fn tcp_positions(&self, q: &Tensor) -> Result<Tensor> {
        let b = q.dims()[0];
        let mut t = self
            .eye
            .unsqueeze(0)?
            .broadcast_as((b, 4, 4))?
            .contiguous()?;
        for (k, (origin, kk, kk2)) in self.joints.iter().enumerate() {
            let qk = q.narrow(1, k, 1)?.reshape((b, 1, 1))?;
            let rot = self
                .eye
                .unsqueeze(0)?
                .broadcast_add(&qk.sin()?.broadcast_mul(&kk.unsqueeze(0)?)?)?
                .broadcast_add(
                    &qk.cos()?
                        .affine(-1.0, 1.0)?
                        .broadcast_mul(&kk2.unsqueeze(0)?)?,
                )?;
            let step = origin.unsqueeze(0)?.broadcast_as((b, 4, 4))?.matmul(&rot)?;
            t = t.matmul(&step)?;
        }
        let t = t.matmul(
            &self
                .tcp
                .unsqueeze(0)?
                .broadcast_as((b, 4, 4))?
                .contiguous()?,
        )?;
        Ok(t.narrow(1, 0, 3)?.narrow(2, 3, 1)?.squeeze(2)?)
    }

    /// TCP positions (B, 3) of normalized 7-channel configurations (B, 7) (the gripper
    /// channel is ignored).
    pub fn tcp_of_normalized(&self, x: &Tensor) -> Result<Tensor> {
        let q = x
            .narrow(1, 0, 6)?
            .broadcast_mul(&self.std)?
            .broadcast_add(&self.mean)?;
        self.tcp_positions(&q)
    }

    /// Mean squared distance, cm², between the TCP positions of the normalized goals
    /// `pred` and `target` (both (B, 7)).
    pub fn landing_mse_cm2(&self, pred: &Tensor, target: &Tensor) -> Result<Tensor> {
        let d = (self.tcp_of_normalized(pred)? - self.tcp_of_normalized(target)?)?;
        Ok((d * 100.0)?.sqr()?.sum(1)?.mean_all()?)
    }

    /// [`Self::landing_mse_cm2`] of the trajectories `pred` and `target` (both (B, T, 7),
    /// normalized) over the samples where `target`'s gripper is open, where the cube is let
    /// go; `None` when no sample is.
    pub fn release_mse_cm2(&self, pred: &Tensor, target: &Tensor) -> Result<Option<Tensor>> {
        let (b, t, c) = target.dims3()?;
        let gripper = target
            .narrow(2, DOFS - 1, 1)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let open: Vec<u32> = (0..(b * t) as u32)
            .filter(|&i| gripper[i as usize] < self.open_below)
            .collect();
        if open.is_empty() {
            return Ok(None);
        }
        let n = open.len();
        let idx = Tensor::from_vec(open, n, target.device())?;
        let rows = |x: &Tensor| x.reshape((b * t, c))?.index_select(&idx, 0);
        Ok(Some(self.landing_mse_cm2(&rows(pred)?, &rows(target)?)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_simulator_forward_kinematics() {
        let robot = Robot::ur5().unwrap();
        let fk = LandingFk::new(&robot, &JointNorm::identity(), &Device::Cpu).unwrap();
        let qs = [
            [0.0, -1.57, 1.57, -1.57, -1.57, 0.0],
            [0.3, -1.2, 1.4, -0.9, -1.5, 0.4],
            [-0.7, -1.9, 2.1, -2.2, -1.6, -0.3],
        ];
        let flat: Vec<f32> = qs.iter().flatten().map(|&v| v as f32).collect();
        let q = Tensor::from_vec(flat, (3, 6), &Device::Cpu).unwrap();
        let p = fk.tcp_positions(&q).unwrap().to_vec2::<f32>().unwrap();
        for (row, qv) in p.iter().zip(&qs) {
            let want = robot.fk(qv).translation.vector;
            for i in 0..3 {
                assert!(
                    (row[i] as f64 - want[i]).abs() < 1e-4,
                    "{row:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn the_release_term_sees_only_the_open_gripper_samples() -> Result<()> {
        let dev = Device::Cpu;
        let norm = JointNorm::identity();
        let fk = LandingFk::new(&mpn_sim::Robot::ur5()?, &norm, &dev)?;
        // Two trajectories of four samples: the gripper opens at sample 2 in the first and
        // never in the second.
        let (b, t) = (2, 4);
        let mut target = vec![0.3f32; b * t * DOFS];
        for (r, row) in target.chunks_exact_mut(DOFS).enumerate() {
            row[DOFS - 1] = if r < t && r % t >= 2 { 0.0 } else { 1.0 };
        }
        let tensor = |v: &[f32]| Tensor::from_slice(v, (b, t, DOFS), &dev);
        let y = tensor(&target)?;
        let same = fk.release_mse_cm2(&y, &y)?.unwrap();
        assert!(same.to_scalar::<f32>()?.abs() < 1e-9);
        // Off-target arm joints while the gripper is closed do not count …
        let mut closed_off = target.clone();
        for r in [0, 1, 4, 5, 6, 7] {
            closed_off[r * DOFS] += 0.2;
        }
        let r = fk.release_mse_cm2(&tensor(&closed_off)?, &y)?.unwrap();
        assert!(r.to_scalar::<f32>()?.abs() < 1e-9);
        // … while the gripper is open they do: 0.2 rad of the base at sample 3.
        let mut open_off = target.clone();
        open_off[3 * DOFS] += 0.2;
        let r = fk.release_mse_cm2(&tensor(&open_off)?, &y)?.unwrap();
        let want = {
            let q = |v: &[f32]| std::array::from_fn::<f64, 6, _>(|j| v[j] as f64);
            let robot = mpn_sim::Robot::ur5()?;
            let a = robot.fk(&q(&open_off[3 * DOFS..])).translation.vector;
            let c = robot.fk(&q(&target[3 * DOFS..])).translation.vector;
            // One of the two open samples differs: the mean over them halves it.
            (a - c).norm_squared() * 1e4 / 2.0
        };
        let got = r.to_scalar::<f32>()? as f64;
        assert!((got - want).abs() < 1e-3 * want.max(1.0), "{got} vs {want}");
        // A batch whose gripper never opens has no release term.
        let shut = vec![1.0f32; b * t * DOFS];
        assert!(fk
            .release_mse_cm2(&tensor(&shut)?, &tensor(&shut)?)?
            .is_none());
        Ok(())
    }
}
