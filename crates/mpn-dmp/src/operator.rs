//! Host-side (f64) construction of the phase, the basis and the linear rollout operator.
//!
//! The discrete system is linear time-invariant in its state `(y, z)` and driven by
//! `(y0, g, f_n)`, so every sample `y_n` is a fixed linear combination of `y0`, `g` and the
//! forcing terms `f_0 … f_{n-1}`. We compute those combinations once, by running the very
//! same recursion as the step-wise integrator on unit inputs.

use crate::DmpConfig;

/// Phase, basis activations and operators for one configuration, all in f64.
#[derive(Clone, Debug)]
pub(crate) struct Operators {
    /// Phase x_n, n = 0..T.
    pub phase: Vec<f64>,
    /// Basis centres c_i in phase space.
    pub centres: Vec<f64>,
    /// Basis widths h_i.
    pub widths: Vec<f64>,
    /// Normalized, phase-gated basis Φ[n][i] = x_n ψ_i(x_n) / Σ_j ψ_j(x_n), row-major (T, K).
    pub forcing_basis: Vec<f64>,
    /// Position operator, row-major (K + 2, T): rows y0, g, then one row per basis function.
    pub position: Vec<f64>,
    /// Velocity operator (dy/dt), same layout as `position`.
    pub velocity: Vec<f64>,
}

/// One step of the semi-implicit Euler recursion; the single definition both the
/// operator construction and the documentation refer to.
#[inline]
pub(crate) fn euler_step(cfg: &DmpConfig, y: f64, z: f64, g: f64, f: f64) -> (f64, f64) {
    let k = cfg.dt / cfg.tau;
    let z_next = z + k * (cfg.alpha_z * (cfg.beta_z * (g - y) - z) + f);
    let y_next = y + k * z_next;
    (y_next, z_next)
}

impl Operators {
    pub(crate) fn new(cfg: &DmpConfig) -> Self {
        let (t_len, k_len) = (cfg.steps, cfg.basis);
        let phase: Vec<f64> = (0..t_len)
            .map(|n| (-cfg.alpha_x * n as f64 * cfg.dt / cfg.tau).exp())
            .collect();
        // Centres evenly spaced in time over [0, τ], mapped through the phase.
        let centres: Vec<f64> = (0..k_len)
            .map(|i| {
                let s = if k_len == 1 {
                    0.0
                } else {
                    i as f64 / (k_len - 1) as f64
                };
                (-cfg.alpha_x * s).exp()
            })
            .collect();
        let widths: Vec<f64> = (0..k_len)
            .map(|i| {
                let gap = if k_len == 1 {
                    1.0 - (-cfg.alpha_x).exp()
                } else if i + 1 < k_len {
                    centres[i] - centres[i + 1]
                } else {
                    centres[i - 1] - centres[i]
                };
                let sigma = cfg.overlap * gap;
                1.0 / (2.0 * sigma * sigma)
            })
            .collect();
        let mut forcing_basis = vec![0.0; t_len * k_len];
        for (n, &x) in phase.iter().enumerate() {
            let row = &mut forcing_basis[n * k_len..(n + 1) * k_len];
            // Log-sum-exp normalization: far from every centre all ψ underflow otherwise.
            let logs: Vec<f64> = (0..k_len)
                .map(|i| -widths[i] * (x - centres[i]).powi(2))
                .collect();
            let m = logs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let sum: f64 = logs.iter().map(|l| (l - m).exp()).sum();
            for (r, l) in row.iter_mut().zip(&logs) {
                *r = x * (l - m).exp() / sum;
            }
        }

        // Responses of the recursion to unit inputs.
        let simulate = |y0: f64, g: f64, f_at: Option<usize>| -> (Vec<f64>, Vec<f64>) {
            let (mut y, mut z) = (y0, 0.0);
            let mut ys = Vec::with_capacity(t_len);
            let mut vs = Vec::with_capacity(t_len);
            for n in 0..t_len {
                ys.push(y);
                vs.push(z / cfg.tau);
                let f = if f_at == Some(n) { 1.0 } else { 0.0 };
                (y, z) = euler_step(cfg, y, z, g, f);
            }
            (ys, vs)
        };
        let (a_pos, a_vel) = simulate(1.0, 0.0, None);
        let (b_pos, b_vel) = simulate(0.0, 1.0, None);
        // Impulse response: a unit force at step 0, seen at every later step.
        let (h_pos, h_vel) = simulate(0.0, 0.0, Some(0));

        let mut position = vec![0.0; (k_len + 2) * t_len];
        let mut velocity = vec![0.0; (k_len + 2) * t_len];
        position[..t_len].copy_from_slice(&a_pos);
        position[t_len..2 * t_len].copy_from_slice(&b_pos);
        velocity[..t_len].copy_from_slice(&a_vel);
        velocity[t_len..2 * t_len].copy_from_slice(&b_vel);
        // M[i][n] = Σ_{m<n} h[n-m] Φ[m][i].
        for i in 0..k_len {
            let (prow, vrow) = (
                &mut position[(2 + i) * t_len..(3 + i) * t_len],
                &mut velocity[(2 + i) * t_len..(3 + i) * t_len],
            );
            for n in 1..t_len {
                let (mut p, mut v) = (0.0, 0.0);
                for m in 0..n {
                    let phi = forcing_basis[m * k_len + i];
                    p += h_pos[n - m] * phi;
                    v += h_vel[n - m] * phi;
                }
                prow[n] = p;
                vrow[n] = v;
            }
        }
        // Entries below 1e-30 (far-away basis functions, long-decayed responses) would be
        // subnormal in f32, and subnormal operands slow the matmul down several-fold on x86.
        // Flushing them to zero changes results by less than 1e-30 relative.
        for v in forcing_basis
            .iter_mut()
            .chain(position.iter_mut())
            .chain(velocity.iter_mut())
        {
            if v.abs() < 1e-30 {
                *v = 0.0;
            }
        }
        Self {
            phase,
            centres,
            widths,
            forcing_basis,
            position,
            velocity,
        }
    }

    /// The ridge-regularised least-squares fit as a projection. `self` must be built for a
    /// horizon of `2T`, twice the demonstration's `t_demo = T` samples: the fit asks the
    /// rollout to follow the demo for T samples and then to *stay* at the goal for T more,
    /// so the fitted forcing term cannot push the system away from g after the nominal
    /// duration (large weights on the last basis functions would otherwise do so).
    ///
    /// With M (2T, K) mapping effective weights v = (g − y0)·w to positions, the hold target
    /// for n ≥ T is g, i.e. a residual of aₙ (g − y0). Returns `(P, q)` with P (T, K)
    /// row-major and q (K) such that `w = r P / (g − y0) + q`, where r (1, T) is the demo
    /// minus the y0/g responses.
    pub(crate) fn fit_projection(&self, t_demo: usize, ridge: f64) -> (Vec<f64>, Vec<f64>) {
        let t_len = self.phase.len();
        let k_len = self.centres.len();
        debug_assert!(t_len >= t_demo);
        let m = |n: usize, i: usize| self.position[(2 + i) * t_len + n];
        let mut gram = vec![0.0; k_len * k_len];
        for i in 0..k_len {
            for j in 0..=i {
                let s: f64 = (0..t_len).map(|n| m(n, i) * m(n, j)).sum();
                gram[i * k_len + j] = s;
                gram[j * k_len + i] = s;
            }
        }
        let trace: f64 = (0..k_len).map(|i| gram[i * k_len + i]).sum();
        let lambda = ridge * trace / k_len as f64 + f64::MIN_POSITIVE;
        for i in 0..k_len {
            gram[i * k_len + i] += lambda;
        }
        let chol = cholesky(&gram, k_len);
        // Rows of M (MᵀM + λI)⁻¹, one per sample.
        let mut rows = vec![0.0; t_len * k_len];
        let mut col = vec![0.0; k_len];
        for n in 0..t_len {
            for (i, c) in col.iter_mut().enumerate() {
                *c = m(n, i);
            }
            cholesky_solve(&chol, k_len, &mut col);
            rows[n * k_len..(n + 1) * k_len].copy_from_slice(&col);
        }
        let mut q = vec![0.0; k_len];
        for n in t_demo..t_len {
            let a_n = self.position[n];
            for (qi, r) in q.iter_mut().zip(&rows[n * k_len..(n + 1) * k_len]) {
                *qi += a_n * r;
            }
        }
        rows.truncate(t_demo * k_len);
        (rows, q)
    }
}

/// Lower Cholesky factor of a symmetric positive-definite row-major matrix. The ridge term
/// guarantees positive definiteness; a K×K solve is all the fit needs, so no linear-algebra
/// dependency is pulled into this crate.
fn cholesky(a: &[f64], n: usize) -> Vec<f64> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            if i == j {
                l[i * n + i] = (a[i * n + i] - s).max(f64::MIN_POSITIVE).sqrt();
            } else {
                l[i * n + j] = (a[i * n + j] - s) / l[j * n + j];
            }
        }
    }
    l
}

fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i * n + k] * b[k]).sum();
        b[i] = (b[i] - s) / l[i * n + i];
    }
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| l[k * n + i] * b[k]).sum();
        b[i] = (b[i] - s) / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn position_operator_rows_sum_to_one_for_y0_and_g() {
        let cfg = DmpConfig::new(1, 5, 50, 0.02);
        let op = Operators::new(&cfg);
        for n in 0..cfg.steps {
            let s = op.position[n] + op.position[cfg.steps + n];
            assert!((s - 1.0).abs() < 1e-12, "a_n + b_n = {s} at n = {n}");
        }
    }

    #[test]
    fn cholesky_solves_a_known_system() {
        let a = [4.0, 2.0, 2.0, 3.0];
        let l = cholesky(&a, 2);
        let mut b = [2.0, 1.0];
        cholesky_solve(&l, 2, &mut b);
        // 4x + 2y = 2, 2x + 3y = 1  =>  x = 0.5, y = 0.
        assert!((b[0] - 0.5).abs() < 1e-12 && b[1].abs() < 1e-12, "{b:?}");
    }

    #[test]
    fn phase_follows_closed_form() {
        let cfg = DmpConfig::new(1, 10, 101, 0.01);
        let op = Operators::new(&cfg);
        assert!((op.phase[0] - 1.0).abs() < 1e-15);
        assert!(
            (op.phase[100] - 0.01).abs() < 1e-12,
            "x(tau) = {}",
            op.phase[100]
        );
    }
}
