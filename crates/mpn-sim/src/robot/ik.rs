//! Damped least-squares (Levenberg–Marquardt) inverse kinematics with deterministic
//! restarts.

use nalgebra::{Isometry3, Matrix6, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::kinematics::rot_error;
use super::{finite, Robot, IK_ORIENTATION_TOLERANCE, IK_POSITION_TOLERANCE};
use crate::SimError;

impl Robot {
    /// Inverse kinematics (damped least squares) for the full TCP pose, respecting joint
    /// limits. Starts from `seed`; if that does not converge, retries from deterministic
    /// perturbations of the seed and then from random configurations (so the answer may be
    /// on another branch than the seed only when the seed's branch fails).
    /// Succeeds when the error is below [`IK_POSITION_TOLERANCE`] and
    /// [`IK_ORIENTATION_TOLERANCE`].
    pub fn ik(&self, target: &Isometry3<f64>, seed: &[f64; 6]) -> Result<[f64; 6], SimError> {
        self.solve(target, seed, 24)
    }

    /// Like [`Robot::ik`] but only from `seed` (no restarts): the solution stays on the seed's
    /// branch, which is what continuous trajectories need.
    pub fn ik_local(&self, target: &Isometry3<f64>, seed: &[f64; 6]) -> Result<[f64; 6], SimError> {
        self.solve(target, seed, 0)
    }

    fn solve(
        &self,
        target: &Isometry3<f64>,
        seed: &[f64; 6],
        restarts: usize,
    ) -> Result<[f64; 6], SimError> {
        let t = target.translation.vector;
        let r = target.rotation.coords;
        if !(finite(t.as_slice()) && finite(r.as_slice())) {
            return Err(SimError::InvalidArgument {
                what: "target",
                message: "IK target pose is not finite".into(),
            });
        }
        if !finite(seed) {
            return Err(SimError::InvalidArgument {
                what: "seed",
                message: "IK seed configuration is not finite".into(),
            });
        }
        let mut best = (f64::INFINITY, f64::INFINITY);
        let mut rng = ChaCha8Rng::seed_from_u64(0x005e_ed1c);
        for attempt in 0..=restarts {
            let start = if attempt == 0 {
                *seed
            } else if attempt <= 6 {
                let s = 0.25 * attempt as f64;
                std::array::from_fn(|i| seed[i] + rng.random_range(-s..=s))
            } else {
                std::array::from_fn(|_| {
                    rng.random_range(-std::f64::consts::PI..=std::f64::consts::PI)
                })
            };
            let (q, pe, oe) = self.dls(target, &self.clamp(&start));
            if pe < IK_POSITION_TOLERANCE && oe < IK_ORIENTATION_TOLERANCE {
                return Ok(q);
            }
            if pe + 0.1 * oe < best.0 + 0.1 * best.1 {
                best = (pe, oe);
            }
        }
        Err(SimError::IkFailed {
            context: String::new(),
            position_error_m: best.0,
            orientation_error_rad: best.1,
        })
    }

    /// One Levenberg–Marquardt-damped least-squares descent from `q0`.
    fn dls(&self, target: &Isometry3<f64>, q0: &[f64; 6]) -> ([f64; 6], f64, f64) {
        // Orientation errors are weighted so 1 rad counts like 0.3 m.
        const W_ROT: f64 = 0.3;
        let weighted = |q: &[f64; 6]| -> (Vector6<f64>, f64, f64) {
            let p = self.fk(q);
            let ep = target.translation.vector - p.translation.vector;
            let er = rot_error(&target.rotation, &p.rotation);
            let e = Vector6::new(ep.x, ep.y, ep.z, W_ROT * er.x, W_ROT * er.y, W_ROT * er.z);
            (e, ep.norm(), er.norm())
        };
        let mut q = *q0;
        let (mut e, mut pe, mut oe) = weighted(&q);
        let mut cost = e.norm_squared();
        let mut lambda = 1e-2_f64;
        for _ in 0..300 {
            if pe < 1e-7 && oe < 1e-6 {
                break;
            }
            let mut jac = self.jacobian(&q);
            for row in 3..6 {
                for c in 0..6 {
                    jac[(row, c)] *= W_ROT;
                }
            }
            let a = jac * jac.transpose() + Matrix6::identity() * (lambda * lambda);
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let dq = jac.transpose() * chol.solve(&e);
            let step = dq.amax();
            let scale = if step > 0.4 { 0.4 / step } else { 1.0 };
            let cand = self.clamp(&std::array::from_fn(|i| q[i] + scale * dq[i]));
            let (e2, pe2, oe2) = weighted(&cand);
            let c2 = e2.norm_squared();
            if c2 < cost {
                q = cand;
                e = e2;
                pe = pe2;
                oe = oe2;
                cost = c2;
                lambda = (lambda * 0.3).max(1e-6);
            } else {
                lambda *= 5.0;
                if lambda > 1e3 {
                    break;
                }
            }
        }
        (q, pe, oe)
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Translation3;

    use super::*;
    use crate::robot::{tool_down, HOME_JOINTS};

    #[test]
    fn ik_recovers_pose_near_home() {
        let r = Robot::ur5().unwrap();
        let target = Isometry3::from_parts(Translation3::new(0.45, 0.1, 0.2), tool_down(0.3));
        let q = r.ik(&target, &HOME_JOINTS).unwrap();
        let (pe, oe) = r.pose_error(&q, &target);
        assert!(pe < 1e-5 && oe < 1e-4, "{pe} {oe}");
    }
}
