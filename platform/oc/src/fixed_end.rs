//! Fixed-end problems: `min Σ c + h` subject to the dynamics and the terminal constraint
//! `x_T = x*`, by the method of multipliers (an augmented Lagrangian on the final state).
//!
//! Each outer iteration solves the unconstrained problem whose final cost is
//! `h(x_T) + νᵀ(x_T − x*) + ρ/2 ‖x_T − x*‖²` with the engine's DDP (warm-started from the
//! previous controls), then updates `ν ← ν + ρ (x_T − x*)` and raises ρ, by as much as the
//! observed contraction asks for, when the constraint residual did not shrink enough. Until the
//! constraint is met the inner solves are inexact Gauss–Newton ones; then one exact solve to
//! the caller's tolerance polishes the result. At the end the trajectory satisfies the
//! constrained problem's PMP conditions with multiplier ν: `λ_T = ∂h/∂x_T + ν`, every stage's as
//! before.

use crate::ddp::{solve, DdpOptions, Hessian, Solution};
use crate::derivs::StageJacobian;
use crate::derivs::{
    DynModel, ExpansionOrder, FinalDerivs, ParamBlocks, StageDerivs, StageExpansion,
};
use crate::discretize::Discretization;
use crate::error::{OcError, OcResult};
use crate::model::{ModelInfo, Stage};
use crate::problem::{check_len, Problem};
use nalgebra::{DMatrix, DVector};

/// Settings of the multiplier updates (the inner solves use [`DdpOptions`]).
#[derive(Clone, Debug)]
pub struct FixedEndOptions {
    /// Stop when `‖x_T − x*‖∞` is at most this.
    pub tolerance: f64,
    /// Initial penalty weight ρ.
    pub rho_init: f64,
    /// Factor ρ grows by when an update shrank the residual by less than 4×.
    pub rho_growth: f64,
    /// Largest penalty weight.
    pub rho_max: f64,
    /// Largest number of multiplier updates.
    pub max_updates: usize,
}

impl Default for FixedEndOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-8,
            rho_init: 10.0,
            rho_growth: 10.0,
            rho_max: 1e10,
            max_updates: 40,
        }
    }
}

/// A solution of a fixed-end problem.
#[derive(Clone, Debug)]
pub struct FixedEndSolution {
    /// The last inner solution: trajectory, costates (`λ_T` includes ν), iterations and PMP
    /// residual of the augmented problem; its `cost` is the augmented one.
    pub solution: Solution,
    /// `Σ c + h` of the trajectory, without the penalty.
    pub cost: f64,
    /// The terminal constraint's multipliers ν (length n): `∂J*/∂x* = −ν`.
    pub multipliers: DVector<f64>,
    /// `‖x_T − x*‖∞` at the solution.
    pub constraint_residual: f64,
    /// Multiplier updates done.
    pub updates: usize,
}

/// Solves `problem` with its final state pinned to `target`, from the control guess `warm`.
pub fn solve_fixed_end(
    problem: &Problem,
    target: &[f64],
    warm: Option<&[DVector<f64>]>,
    opts: &DdpOptions,
    fixed: &FixedEndOptions,
) -> OcResult<FixedEndSolution> {
    let n = problem.model.info().n();
    check_len("terminal target", target.len(), n)?;
    if target.iter().any(|v| !v.is_finite()) {
        return Err(OcError::Invalid {
            what: "terminal target".into(),
            reason: "every entry must be finite".into(),
        });
    }
    let target = DVector::from_column_slice(target);
    let mut nu = DVector::zeros(n);
    let mut rho = fixed.rho_init;
    let mut controls = warm.map(<[_]>::to_vec);
    let mut previous = f64::INFINITY;
    // While the constraint is far from met, the inner solves are inexact Gauss–Newton ones
    // (an exact DDP iteration costs the dynamics' second derivatives, several times a
    // Gauss–Newton one, and its quadratic convergence is wasted on a problem the next
    // multiplier update changes); once the residual is within tolerance, a warm exact solve
    // to `opts.tolerance` polishes the answer, so the returned trajectory has the exact
    // expansion and the full PMP certificate.
    let mut polishing = opts.hessian == Hessian::GaussNewton;
    for update in 1..=fixed.max_updates {
        let pinned = Pinned {
            inner: problem.model,
            target: &target,
            nu: &nu,
            rho,
        };
        let augmented = Problem {
            model: &pinned,
            ..problem.clone()
        };
        let inner = if polishing {
            opts.clone()
        } else {
            DdpOptions {
                hessian: Hessian::GaussNewton,
                tolerance: opts.tolerance.max(INEXACT * previous.min(1.0)),
                ..opts.clone()
            }
        };
        let solution = solve(&augmented, controls.as_deref(), &inner)?;
        let gap = &solution.traj.x[problem.horizon] - &target;
        let residual = gap.amax();
        if residual <= fixed.tolerance && !polishing {
            // Polish at the same multipliers before judging the result.
            polishing = true;
            controls = Some(solution.traj.u);
            continue;
        }
        nu += &gap * rho;
        if residual <= fixed.tolerance {
            return Ok(FixedEndSolution {
                cost: problem.cost(&solution.traj),
                solution,
                multipliers: nu,
                constraint_residual: residual,
                updates: update,
            });
        }
        if residual > 0.25 * previous {
            rho = (rho * penalty_growth(residual / previous, fixed.rho_growth)).min(fixed.rho_max);
        }
        previous = residual;
        controls = Some(solution.traj.u);
    }
    Err(OcError::ConstraintLimit {
        updates: fixed.max_updates,
        residual: previous,
        tolerance: fixed.tolerance,
    })
}

/// The inexact inner solves stop at this fraction of the last constraint residual (as a
/// scaled PMP residual; never below the caller's tolerance).
const INEXACT: f64 = 1e-3;

/// The factor ρ grows by after an update that shrank the residual only by `ratio` (> 1/4).
///
/// On a linear-quadratic problem an update contracts the residual by `1/(1 + ρσ)` along each
/// eigenvector of the final state's compliance (σ its eigenvalue), so `ρσ ≈ (1 − ratio)/ratio`
/// for the slowest one, and the factor that would make the next contraction 1/20 follows. It
/// is at least `base` (the residual may have grown: nothing to extrapolate from) and at most
/// 1000: a stiff penalty ill-conditions the inner solves, so ρ never leaps past what the
/// observed rate asks for.
fn penalty_growth(ratio: f64, base: f64) -> f64 {
    const TARGET: f64 = 1.0 / 20.0;
    if ratio.is_nan() || ratio >= 1.0 {
        return base;
    }
    let wanted = (1.0 - TARGET) / TARGET / ((1.0 - ratio) / ratio);
    wanted.clamp(base, 1e3)
}

/// `inner` with the augmented-Lagrangian terminal cost `νᵀ(x − x*) + ρ/2 ‖x − x*‖²` added.
/// Every stage method delegates, so the inner model's batched kernels are kept.
struct Pinned<'a> {
    inner: &'a dyn DynModel,
    target: &'a DVector<f64>,
    nu: &'a DVector<f64>,
    rho: f64,
}

impl Pinned<'_> {
    fn gap(&self, x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(x) - self.target
    }
}

impl DynModel for Pinned<'_> {
    fn info(&self) -> &ModelInfo {
        self.inner.info()
    }
    fn dynamics(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64> {
        self.inner.dynamics(s, x, u, p)
    }
    fn step(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
    ) -> DVector<f64> {
        self.inner.step(disc, s, x, u, p)
    }
    fn step_into(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        out: &mut [f64],
        scratch: &mut [f64],
    ) {
        self.inner.step_into(disc, s, x, u, p, out, scratch)
    }
    fn stage_cost(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> f64 {
        self.inner.stage_cost(s, x, u, p)
    }
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64 {
        let gap = self.gap(x);
        self.inner.final_cost(x, p) + self.nu.dot(&gap) + 0.5 * self.rho * gap.norm_squared()
    }
    fn stage_derivs(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        lam_next: &[f64],
        wrt: &[usize],
    ) -> StageDerivs {
        self.inner.stage_derivs(disc, s, x, u, p, lam_next, wrt)
    }
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs {
        let mut d = self.inner.final_derivs(x, p, wrt);
        let gap = self.gap(x);
        d.cost += self.nu.dot(&gap) + 0.5 * self.rho * gap.norm_squared();
        d.hx += self.nu + &gap * self.rho;
        d.hxx += DMatrix::identity(x.len(), x.len()) * self.rho;
        d
    }
    fn stage_jacobian(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        wrt: &[usize],
    ) -> StageJacobian {
        self.inner.stage_jacobian(disc, s, x, u, p, wrt)
    }
    fn stage_expansions(
        &self,
        disc: &Discretization,
        x: &[DVector<f64>],
        u: &[DVector<f64>],
        p: &[f64],
        order: ExpansionOrder,
        out: &mut [StageExpansion],
    ) {
        self.inner.stage_expansions(disc, x, u, p, order, out)
    }
    fn param_blocks(
        &self,
        disc: &Discretization,
        x: &[DVector<f64>],
        u: &[DVector<f64>],
        p: &[f64],
        lam_next: &[DVector<f64>],
        wrt: &[usize],
        out: &mut [ParamBlocks],
    ) {
        self.inner.param_blocks(disc, x, u, p, lam_next, wrt, out)
    }
}

#[cfg(test)]
mod tests {
    use super::penalty_growth;

    /// A slow contraction asks for the ρ that would contract by 1/20: ratio q means
    /// ρσ = (1 − q)/q, so the factor is 19 q/(1 − q), between the base and 1000.
    #[test]
    fn the_penalty_grows_by_what_the_observed_contraction_asks_for() {
        assert!((penalty_growth(0.5, 10.0) - 19.0).abs() < 1e-12);
        assert!((penalty_growth(0.9, 10.0) - 171.0).abs() < 1e-9);
        assert_eq!(penalty_growth(0.3, 10.0), 10.0);
        assert_eq!(penalty_growth(0.9999, 10.0), 1e3);
        // A residual that grew (or is not a number) says nothing: the base factor.
        assert_eq!(penalty_growth(1.2, 10.0), 10.0);
        assert_eq!(penalty_growth(f64::NAN, 10.0), 10.0);
    }
}
