//! From a directional correction to a cut on θ (spec ch. 5 §3.3, Lemma 5.3.1).
//!
//! Along a plan `ξ = (x_0..x_T, u_0..u_{T−1})`, the gradient of `J(u_{0:T−1}, θ)` with respect to
//! the whole control sequence (states eliminated through the dynamics) is affine in the learned
//! weights θ of a cost linear in them: `∇_{u_s} J = G_s θ + g_s`. `G_s` is `[H1]_s` of the
//! thesis, `g_s` its `[H2 ∇h]_s` plus the parts of the cost that are not learned. Both come from
//! one backward (adjoint) sweep:
//! `Γ_T = ∂²h/∂x∂θ`, `μ_T = ∂h⁰/∂x`; for s = T−1 … 0: `G_s = ∂²c/∂u∂θ + f_uᵀΓ_{s+1}`,
//! `g_s = ∂c⁰/∂u + f_uᵀμ_{s+1}`, `Γ_s = ∂²c/∂x∂θ + f_xᵀΓ_{s+1}`, `μ_s = ∂c⁰/∂x + f_xᵀμ_{s+1}`,
//! with `c⁰`, `h⁰` the costs at θ = 0. (Our `T` controls are the thesis's `T + 1`.)
//!
//! A correction `a` at step `t` says `⟨−∇J(θ*), ā⟩ > 0`, i.e. `hᵀθ* + b < 0` with
//! `h = G_tᵀa`, `b = aᵀg_t`; several in one round add (spec T5-9).

use nalgebra::{DMatrix, DVector};
use oclab_oc::{Discretization, DynModel, Trajectory};

/// One correction: the direction `a ∈ Rᵐ` applied at control step `t`.
#[derive(Clone, Debug, PartialEq)]
pub struct Correction {
    /// Control step (0-based, below the horizon).
    pub t: usize,
    /// Direction in control space.
    pub a: DVector<f64>,
}

/// The half-space `hᵀθ + b ≤ 0` a round of corrections puts on θ*.
#[derive(Clone, Debug, PartialEq)]
pub struct Cut {
    /// Normal `h = Σ G_tᵀ a`.
    pub h: DVector<f64>,
    /// Offset `b = Σ aᵀ g_t`.
    pub b: f64,
}

impl Cut {
    /// `hᵀθ + b` (0 at the plan's own θ, Lemma 5.3.2 (i)).
    pub fn value(&self, theta: &DVector<f64>) -> f64 {
        self.h.dot(theta) + self.b
    }

    /// `|hᵀθ + b| / (‖h‖‖θ‖ + |b|)`: how far the plan at θ is from exact optimality along the
    /// correction (spec T5-2; an unconverged plan gives a wrong cut).
    pub fn relative_residual(&self, theta: &DVector<f64>) -> f64 {
        let scale = self.h.norm() * theta.norm() + self.b.abs();
        self.value(theta).abs() / scale.max(f64::MIN_POSITIVE)
    }
}

/// The affine map `θ ↦ ∇_u J(u, θ)` of a trajectory, stage by stage.
#[derive(Clone, Debug)]
pub struct ReducedGradient {
    /// `G_s` (m × r) for s = 0..T−1.
    pub g_theta: Vec<DMatrix<f64>>,
    /// `g_s` (m) for s = 0..T−1.
    pub g_fixed: Vec<DVector<f64>>,
}

impl ReducedGradient {
    /// The map along `traj` for the learned parameters `learn` of `model` at θ `params` (the
    /// cost must be linear in them; their values in `params` do not matter).
    pub fn along(
        model: &dyn DynModel,
        disc: &Discretization,
        params: &[f64],
        learn: &[usize],
        traj: &Trajectory,
    ) -> Self {
        let theta = DVector::from_iterator(learn.len(), learn.iter().map(|&i| params[i]));
        let horizon = traj.u.len();
        let last = model.final_derivs(traj.x[horizon].as_slice(), params, learn);
        let mut gamma = last.hxp.clone();
        let mut mu = &last.hx - &last.hxp * &theta;
        let n = mu.len();
        let zero = vec![0.0; n];
        let mut g_theta = vec![DMatrix::zeros(0, 0); horizon];
        let mut g_fixed = vec![DVector::zeros(0); horizon];
        for s in (0..horizon).rev() {
            let (x, u) = (traj.x[s].as_slice(), traj.u[s].as_slice());
            let d = model.stage_derivs(disc, disc.stage(s), x, u, params, &zero, learn);
            let fu_t = d.fu.transpose();
            let fx_t = d.fx.transpose();
            g_theta[s] = &d.hup + &fu_t * &gamma;
            g_fixed[s] = &d.cu - &d.hup * &theta + &fu_t * &mu;
            gamma = &d.hxp + &fx_t * &gamma;
            mu = &d.cx - &d.hxp * &theta + fx_t * &mu;
        }
        Self { g_theta, g_fixed }
    }

    /// Number of control steps.
    pub fn horizon(&self) -> usize {
        self.g_fixed.len()
    }

    /// `∇_{u_s} J(u, θ)` at every step for weights `theta`.
    pub fn gradient(&self, theta: &DVector<f64>) -> Vec<DVector<f64>> {
        self.g_theta
            .iter()
            .zip(&self.g_fixed)
            .map(|(g, f)| g * theta + f)
            .collect()
    }

    /// The cut of a round of corrections (the caller checks their steps and dimensions).
    pub fn cut(&self, corrections: &[Correction]) -> Cut {
        let r = self.g_theta.first().map_or(0, |g| g.ncols());
        let mut cut = Cut {
            h: DVector::zeros(r),
            b: 0.0,
        };
        for c in corrections {
            cut.h += self.g_theta[c.t].tr_mul(&c.a);
            cut.b += c.a.dot(&self.g_fixed[c.t]);
        }
        cut
    }
}
