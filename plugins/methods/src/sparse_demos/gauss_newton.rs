//! The Gauss–Newton (Levenberg–Marquardt) outer step of `sparse_demos`: the loss is a sum of
//! squared residuals, so `JᵀJ` is a good model of its Hessian; plain gradient descent crawls
//! along the pendulum's flat valley (spec §2.8.1: e_θ ≈ 0.35 after 400 steps) where this
//! reaches θ* in a few.

use super::waypoints::Fit;
use nalgebra::{DMatrix, DVector};
use oclab_core::learning::Stepped;
use oclab_core::MethodError;

/// Levenberg–Marquardt: each step solves `(JᵀJ + μ D) Δ = −Jᵀr` (D the diagonal of JᵀJ) and
/// tries θ + Δ (projected). The damping follows Nielsen's rule (Madsen, Nielsen & Tingleff,
/// *Methods for non-linear least squares problems*, 2004): from the gain ratio ρ of the actual
/// to the predicted decrease, an accepted trial scales μ by max(1/3, 1 − (2ρ − 1)³); a trial
/// that does not lower the loss, or whose problem cannot be solved, multiplies it by ν, which
/// doubles at each rejection in a row.
pub struct LevenbergMarquardt {
    damping: f64,
    /// Nielsen's growth factor of the damping on rejection.
    growth: f64,
    /// Smallest relative step before the loop stops.
    tolerance: f64,
}

/// Most trials of one step.
const TRIALS: usize = 16;

impl LevenbergMarquardt {
    /// Damping from `damping`; stops when a step changes θ by less than `tolerance` relative.
    pub fn new(damping: f64, tolerance: f64) -> Self {
        Self {
            damping,
            growth: 2.0,
            tolerance,
        }
    }

    fn reject(&mut self) {
        self.damping *= self.growth;
        self.growth *= 2.0;
    }

    /// Moves `theta` from θ_k, where the waypoints fit as `fit`, to an accepted trial. `project`
    /// maps a trial onto the feasible set; `loss` solves and fits one (`None`: no solution).
    pub fn step(
        &mut self,
        theta: &mut [f64],
        fit: Fit,
        project: impl Fn(&mut [f64]),
        mut loss: impl FnMut(&[f64]) -> Option<f64>,
    ) -> Result<Stepped, MethodError> {
        let j = fit.jacobian.ok_or_else(|| MethodError::Failed {
            iteration: None,
            reason: "Gauss–Newton step without a Jacobian (plugin bug)".into(),
        })?;
        let gram = j.tr_mul(&j);
        let rhs = -j.tr_mul(&fit.residual);
        let scale = gram.diagonal().max().max(1e-300);
        let base = DVector::from_column_slice(theta);
        for trial in 1..=TRIALS {
            let mut normal: DMatrix<f64> = gram.clone();
            for i in 0..normal.nrows() {
                normal[(i, i)] += self.damping * gram[(i, i)].max(1e-12 * scale);
            }
            let Some(step) = normal.cholesky().map(|c| c.solve(&rhs)) else {
                self.reject();
                continue;
            };
            let mut next: Vec<f64> = (&base + &step).iter().copied().collect();
            project(&mut next);
            let moved = DVector::from_column_slice(&next) - &base;
            let predicted = fit.loss - (&fit.residual + &j * &moved).norm_squared();
            let trial_loss = loss(&next).filter(|l| *l < fit.loss);
            if let Some(l) = trial_loss {
                theta.copy_from_slice(&next);
                let gain = (fit.loss - l) / predicted.max(1e-300);
                self.damping *= (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0);
                self.damping = self.damping.max(1e-15);
                self.growth = 2.0;
                let moved = moved.norm();
                let small = moved <= self.tolerance * base.norm().max(1e-300);
                return Ok(Stepped {
                    metrics: vec![("lm_damping", self.damping), ("lm_trials", trial as f64)],
                    done: small
                        .then(|| format!("Gauss–Newton step below {:e} relative", self.tolerance)),
                });
            }
            self.reject();
        }
        Ok(Stepped {
            metrics: vec![("lm_damping", self.damping), ("lm_trials", TRIALS as f64)],
            done: Some(format!(
                "Gauss–Newton: no step lowers the loss (damping {:.1e}): a stationary point",
                self.damping
            )),
        })
    }
}
