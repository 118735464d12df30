//! Pontryagin's conditions along a trajectory: costates and the optimality residual.

use crate::derivs::StageExpansion;
use crate::error::{OcError, OcResult};
use crate::problem::{Problem, Trajectory};
use nalgebra::{DMatrix, DVector};

/// Costates `λ_1..λ_T` of a trajectory and how far it is from satisfying `∂H_t/∂u_t = 0`.
#[derive(Clone, Debug)]
pub struct Costates {
    /// `lambda[t - 1]` is `λ_t`, t = 1..T.
    pub lambda: Vec<DVector<f64>>,
    /// `∂H_t/∂u_t = c_u + G_tᵀ λ_{t+1}` for t = 0..T−1: the gradient of the total cost with
    /// respect to `u_t`.
    pub hu: Vec<DVector<f64>>,
    /// Scaled optimality residual (see [`Costates::residual`]).
    pub residual: f64,
}

/// Computes `λ_T = ∂h/∂x_T`, `λ_t = ∂c_t/∂x_t + F_tᵀ λ_{t+1}` backward, and `∂H_t/∂u_t`.
///
/// The residual is `max_t ‖∂H_t/∂u_t‖∞ / (1 + max_t max(‖∂c_t/∂u_t‖∞, ‖G_tᵀλ_{t+1}‖∞))`: the
/// gradient relative to the two terms that cancel at an optimum. Components pushing against an
/// active control bound do not count.
pub fn costates(problem: &Problem, traj: &Trajectory) -> OcResult<Costates> {
    let model = problem.model;
    let p = &problem.params;
    let horizon = problem.horizon;
    let fin = model.final_derivs(traj.x[horizon].as_slice(), p, &[]);
    let mut lam_next = fin.hx;
    if lam_next.iter().any(|v| !v.is_finite()) {
        return Err(OcError::NonFinite {
            what: "final-cost gradient".into(),
            step: horizon,
        });
    }
    let mut lambda = vec![DVector::zeros(0); horizon];
    let mut hu = vec![DVector::zeros(0); horizon];
    let (mut worst, mut scale) = (0.0_f64, 0.0_f64);
    for t in (0..horizon).rev() {
        let d = model.stage_jacobian(
            &problem.disc,
            problem.disc.stage(t),
            traj.x[t].as_slice(),
            traj.u[t].as_slice(),
            p,
            &[],
        );
        let gl = d.fu.tr_mul(&lam_next);
        let g = &d.cu + &gl;
        if g.iter().any(|v| !v.is_finite()) {
            return Err(OcError::NonFinite {
                what: "costate".into(),
                step: t,
            });
        }
        scale = scale.max(d.cu.amax()).max(gl.amax());
        worst = worst.max(projected_amax(problem, &traj.u[t], &g));
        hu[t] = g;
        let lam_t = &d.cx + d.fx.tr_mul(&lam_next);
        lambda[t] = std::mem::replace(&mut lam_next, lam_t);
    }
    Ok(Costates {
        lambda,
        hu,
        residual: worst / (1.0 + scale),
    })
}

/// [`costates`] from expansions already computed along `traj` (the solver's per-iterate
/// expansion), written into `lambda` and `hu` (length T each, entries sized n and m); returns the
/// scaled residual. Does not allocate.
///
/// With feedback `gains` `K_t` (a stabilizing feedback along `traj`, e.g. the solver's last
/// backward pass), the costates follow the closed-loop recursion
/// `λ_t = ∂c_t/∂x_t + F_tᵀ λ_{t+1} + K_tᵀ ∂H_t/∂u_t`, and the residual is the larger of the
/// stationarity residual (scaled as in [`costates`]) and the costate equation's defect
/// `max_t ‖K_tᵀ ∂H_t/∂u_t‖∞`, scaled by its own cancelling terms (`1 + max_t` of
/// `‖∂c_t/∂x_t‖∞` and `‖F_tᵀ λ_{t+1}‖∞`): a PMP residual of the returned (x, u, λ) like the open-loop one, but its
/// rounding errors propagate through the stable closed loop `(F_t + G_t K_t)ᵀ` instead of
/// through `F_tᵀ`. Around an unstable equilibrium held for many steps (a swing-up's upright
/// tail) the open-loop recursion amplifies rounding by `‖F‖^T` — 1.3⁶⁰ ≈ 10⁷ for the pendulum
/// at T = 60 — which puts a floor of ~1e-5 under the open-loop residual of any representable
/// trajectory, while the closed-loop one reaches rounding level.
pub(crate) fn costates_into(
    problem: &Problem,
    traj: &Trajectory,
    exp: &[StageExpansion],
    hx: &DVector<f64>,
    gains: Option<&[DMatrix<f64>]>,
    lambda: &mut [DVector<f64>],
    hu: &mut [DVector<f64>],
) -> OcResult<f64> {
    let horizon = problem.horizon;
    if hx.iter().any(|v| !v.is_finite()) {
        return Err(OcError::NonFinite {
            what: "final-cost gradient".into(),
            step: horizon,
        });
    }
    lambda[horizon - 1].copy_from(hx);
    let (mut worst, mut scale) = (0.0_f64, 0.0_f64);
    // The costate equation's defect and its cancelling terms (closed loop only).
    let (mut defect, mut scale_x) = (0.0_f64, 0.0_f64);
    for t in (0..horizon).rev() {
        let d = &exp[t];
        let (before, after) = lambda.split_at_mut(t);
        let lam_next = &after[0];
        let g = &mut hu[t];
        g.gemv_tr(1.0, &d.fu, lam_next, 0.0);
        let gl_max = g.amax();
        *g += &d.cu;
        if g.iter().any(|v| !v.is_finite()) {
            return Err(OcError::NonFinite {
                what: "costate".into(),
                step: t,
            });
        }
        scale = scale.max(d.cu.amax()).max(gl_max);
        worst = worst.max(projected_amax(problem, &traj.u[t], g));
        if t > 0 {
            let lam_t = &mut before[t - 1];
            lam_t.gemv_tr(1.0, &d.fx, lam_next, 0.0);
            match gains {
                None => *lam_t += &d.cx,
                Some(k) => {
                    // λ_t = ∂c_t/∂x_t + F_tᵀλ_{t+1} + K_tᵀ g_t in one pass; K_tᵀ g_t is the
                    // costate equation's defect, relative to that equation's own cancelling
                    // terms ∂c_t/∂x_t and F_tᵀλ_{t+1}. K_t is m×n, column i is ∂u_t/∂x_t,i.
                    let (kt, gs, cx) = (k[t].as_slice(), g.as_slice(), d.cx.as_slice());
                    let columns = kt.chunks_exact(gs.len());
                    for ((l, column), c) in lam_t.iter_mut().zip(columns).zip(cx) {
                        let v: f64 = column.iter().zip(gs).map(|(a, b)| a * b).sum();
                        scale_x = scale_x.max(l.abs()).max(c.abs());
                        defect = defect.max(v.abs());
                        *l += v + c;
                    }
                }
            }
        }
    }
    Ok((worst / (1.0 + scale)).max(defect / (1.0 + scale_x)))
}

/// `‖g‖∞` without the components that push a control against its active bound.
fn projected_amax(problem: &Problem, u: &DVector<f64>, g: &DVector<f64>) -> f64 {
    let Some(b) = &problem.bounds else {
        return g.amax();
    };
    (0..u.len())
        .filter(|&i| {
            let at_lo = u[i] <= b.lower[i] && g[i] > 0.0;
            let at_hi = u[i] >= b.upper[i] && g[i] < 0.0;
            !(at_lo || at_hi)
        })
        .map(|i| g[i].abs())
        .fold(0.0, f64::max)
}
