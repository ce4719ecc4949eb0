//! Forward kinematics, the geometric Jacobian and pose errors of the arm chain.

use nalgebra::{Isometry3, Matrix6, UnitQuaternion, Vector3};

use super::Robot;

/// Rotation-vector error `log(target * current⁻¹)` (world frame).
pub(super) fn rot_error(
    target: &UnitQuaternion<f64>,
    current: &UnitQuaternion<f64>,
) -> Vector3<f64> {
    (target * current.inverse()).scaled_axis()
}

impl Robot {
    /// Joint frames after each rotation: `frames[0]` is the base (identity),
    /// `frames[k]` the frame of the link after joint `k` (k = 1..=6).
    pub fn frames(&self, q: &[f64; 6]) -> [Isometry3<f64>; 7] {
        let mut f = [Isometry3::identity(); 7];
        for k in 0..6 {
            let j = &self.joints[k];
            f[k + 1] = f[k] * j.origin * UnitQuaternion::from_axis_angle(&j.axis, q[k]);
        }
        f
    }

    /// Forward kinematics: the TCP pose in the base frame.
    pub fn fk(&self, q: &[f64; 6]) -> Isometry3<f64> {
        self.frames(q)[6] * self.tcp
    }

    /// Geometric Jacobian of the TCP (rows: linear velocity xyz, angular velocity xyz;
    /// base frame).
    pub fn jacobian(&self, q: &[f64; 6]) -> Matrix6<f64> {
        let f = self.frames(q);
        let tcp = (f[6] * self.tcp).translation.vector;
        let mut jac = Matrix6::zeros();
        for (k, (fk, joint)) in f.iter().zip(&self.joints).enumerate() {
            let jf = fk * joint.origin;
            let w = jf.rotation * joint.axis.into_inner();
            let v = w.cross(&(tcp - jf.translation.vector));
            jac.fixed_view_mut::<3, 1>(0, k).copy_from(&v);
            jac.fixed_view_mut::<3, 1>(3, k).copy_from(&w);
        }
        jac
    }

    /// Position and orientation error of configuration `q` w.r.t. `target` (metres, radians).
    pub fn pose_error(&self, q: &[f64; 6], target: &Isometry3<f64>) -> (f64, f64) {
        let p = self.fk(q);
        (
            (target.translation.vector - p.translation.vector).norm(),
            rot_error(&target.rotation, &p.rotation).norm(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_differences() {
        let r = Robot::ur5().unwrap();
        let q = [0.3, -1.2, 1.4, -0.9, -1.5, 0.4];
        let jac = r.jacobian(&q);
        let h = 1e-6;
        let p0 = r.fk(&q);
        for k in 0..6 {
            let mut q2 = q;
            q2[k] += h;
            let p1 = r.fk(&q2);
            let dv = (p1.translation.vector - p0.translation.vector) / h;
            let dw = rot_error(&p1.rotation, &p0.rotation) / h;
            for i in 0..3 {
                assert!((dv[i] - jac[(i, k)]).abs() < 1e-5, "v {i} {k}");
                assert!((dw[i] - jac[(3 + i, k)]).abs() < 1e-5, "w {i} {k}");
            }
        }
    }
}
