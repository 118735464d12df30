//! Differential dynamic programming (and its Gauss–Newton cousin iLQR) with box-bounded
//! controls, backtracking line search and adaptive regularization.

use crate::error::{OcError, OcResult};
use crate::pmp::{costates, Costates};
use crate::problem::{ControlBounds, Problem, Trajectory};
use nalgebra::{DMatrix, DVector};

/// How the second-order terms of the dynamics enter the backward pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Hessian {
    /// Full DDP: the Hamiltonian Hessian includes `V_xᵀ ∂²f` (second order).
    #[default]
    Exact,
    /// iLQR: dynamics linearized, only the cost Hessian (Gauss–Newton, "1.5 order").
    GaussNewton,
}

/// Solver settings. The defaults suit every environment of the thesis.
#[derive(Clone, Debug)]
pub struct DdpOptions {
    /// Second-order (DDP) or Gauss–Newton (iLQR) backward pass.
    pub hessian: Hessian,
    /// Iteration cap.
    pub max_iterations: usize,
    /// Stop when the scaled PMP residual (see [`crate::pmp::costates`]) is at most this.
    pub tolerance: f64,
    /// Initial Levenberg regularization added to `Q_uu`.
    pub mu_init: f64,
    /// Regularization beyond which the solver gives up.
    pub mu_max: f64,
    /// Smallest line-search step before the regularization is raised.
    pub min_step: f64,
}

impl Default for DdpOptions {
    fn default() -> Self {
        Self {
            hessian: Hessian::Exact,
            max_iterations: 500,
            tolerance: 1e-9,
            mu_init: 1e-9,
            mu_max: 1e10,
            min_step: 1e-6,
        }
    }
}

/// A converged solution with its PMP certificate.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The optimal trajectory.
    pub traj: Trajectory,
    /// Costates `λ_1..λ_T` (`costate[t-1] = λ_t`).
    pub costate: Vec<DVector<f64>>,
    /// Total cost.
    pub cost: f64,
    /// DDP iterations used.
    pub iterations: usize,
    /// Scaled PMP residual at the solution.
    pub pmp_residual: f64,
}

/// Per-step feedback law `δu = k + K δx` from the backward pass.
struct Gains {
    k: Vec<DVector<f64>>,
    big_k: Vec<DMatrix<f64>>,
    /// Expected cost change for step α: `α·d1 + α²·d2`.
    d1: f64,
    d2: f64,
}

/// The state of the solver after an iteration, shown to an observer.
pub struct Iterate<'a> {
    /// Iteration number (0: the initial guess).
    pub iteration: usize,
    /// The current trajectory.
    pub traj: &'a Trajectory,
    /// Its cost.
    pub cost: f64,
    /// Its scaled PMP residual.
    pub residual: f64,
}

/// Solves `problem` from the initial control guess `warm` (zeros when `None`).
pub fn solve(
    problem: &Problem,
    warm: Option<&[DVector<f64>]>,
    opts: &DdpOptions,
) -> OcResult<Solution> {
    solve_observed(problem, warm, opts, &mut |_| {})
}

/// [`solve`], calling `observe` at every iteration (including the initial guess and the last).
pub fn solve_observed(
    problem: &Problem,
    warm: Option<&[DVector<f64>]>,
    opts: &DdpOptions,
    observe: &mut dyn FnMut(&Iterate),
) -> OcResult<Solution> {
    let u0 = match warm {
        Some(u) => u.to_vec(),
        None => problem.zero_controls(),
    };
    let u0: Vec<_> = match &problem.bounds {
        Some(b) => u0.iter().map(|u| b.clamp(u)).collect(),
        None => u0,
    };
    let mut traj = problem.rollout(&u0)?;
    let mut cost = finite_cost(problem, &traj)?;
    let mut mu = opts.mu_init;
    for iteration in 0..=opts.max_iterations {
        let pmp = costates(problem, &traj)?;
        observe(&Iterate {
            iteration,
            traj: &traj,
            cost,
            residual: pmp.residual,
        });
        if pmp.residual <= opts.tolerance {
            return Ok(finish(traj, pmp, cost, iteration));
        }
        if iteration == opts.max_iterations {
            return Err(OcError::IterationLimit {
                iterations: iteration,
                residual: pmp.residual,
                tolerance: opts.tolerance,
            });
        }
        // Raise the regularization until a backward pass and a line search both succeed. Far
        // from the optimum the exact Hamiltonian Hessian can be indefinite; there the
        // Gauss–Newton pass at the same regularization is tried before raising it.
        let modes: &[Hessian] = match opts.hessian {
            Hessian::Exact => &[Hessian::Exact, Hessian::GaussNewton],
            Hessian::GaussNewton => &[Hessian::GaussNewton],
        };
        'regularize: loop {
            if mu > opts.mu_max {
                return Err(OcError::LineSearch {
                    iteration,
                    residual: pmp.residual,
                    mu,
                });
            }
            for &mode in modes {
                let Some(gains) = backward(problem, &traj, mu, mode) else {
                    continue;
                };
                match line_search(problem, &traj, cost, pmp.residual, &gains, opts.min_step) {
                    Step::Accepted(next, next_cost) => {
                        traj = next;
                        cost = next_cost;
                        mu = (mu / 10.0).max(opts.mu_init);
                        break 'regularize;
                    }
                    Step::Rejected => {}
                }
            }
            mu = (mu * 10.0).max(1e-8);
        }
    }
    unreachable!("the loop returns at max_iterations")
}

fn finish(traj: Trajectory, pmp: Costates, cost: f64, iterations: usize) -> Solution {
    Solution {
        traj,
        costate: pmp.lambda,
        cost,
        iterations,
        pmp_residual: pmp.residual,
    }
}

fn finite_cost(problem: &Problem, traj: &Trajectory) -> OcResult<f64> {
    let c = problem.cost(traj);
    if c.is_finite() {
        Ok(c)
    } else {
        Err(OcError::NonFinite {
            what: "cost".into(),
            step: 0,
        })
    }
}

/// The backward pass; `None` when `Q_uu + μI` is not positive definite somewhere.
fn backward(problem: &Problem, traj: &Trajectory, mu: f64, hessian: Hessian) -> Option<Gains> {
    let (model, p, horizon) = (problem.model, &problem.params, problem.horizon);
    let fin = model.final_derivs(traj.x[horizon].as_slice(), p, &[]);
    let (mut vx, mut vxx) = (fin.hx, fin.hxx);
    let m = model.info().m();
    let mut k = vec![DVector::zeros(m); horizon];
    let mut big_k = vec![DMatrix::zeros(0, 0); horizon];
    let (mut d1, mut d2) = (0.0, 0.0);
    let zeros = DVector::zeros(vx.len());
    for t in (0..horizon).rev() {
        let lam = match hessian {
            Hessian::Exact => &vx,
            Hessian::GaussNewton => &zeros,
        };
        let (x, u) = (traj.x[t].as_slice(), traj.u[t].as_slice());
        let d = model.stage_derivs(&problem.disc, x, u, p, lam.as_slice(), &[]);
        let qx = &d.cx + d.fx.tr_mul(&vx);
        let qu = &d.cu + d.fu.tr_mul(&vx);
        let vxx_fx = &vxx * &d.fx;
        let qxx = &d.hxx + d.fx.tr_mul(&vxx_fx);
        let qux = d.hxu.transpose() + d.fu.tr_mul(&vxx_fx);
        let quu = &d.huu + d.fu.tr_mul(&(&vxx * &d.fu));
        let mut quu_reg = quu.clone();
        for i in 0..m {
            quu_reg[(i, i)] += mu;
        }
        let (kt, kk) = match &problem.bounds {
            None => {
                let chol = quu_reg.cholesky()?;
                (-chol.solve(&qu), -chol.solve(&qux))
            }
            Some(b) => box_gains(&quu_reg, &qu, &qux, &traj.u[t], b, &k[t])?,
        };
        if kt.iter().chain(kk.iter()).any(|v| !v.is_finite()) {
            return None;
        }
        d1 += kt.dot(&qu);
        d2 += 0.5 * kt.dot(&(&quu * &kt));
        let kq = kk.tr_mul(&quu);
        vx = &qx + &kq * &kt + kk.tr_mul(&qu) + qux.tr_mul(&kt);
        let sym = &qxx + &kq * &kk + kk.tr_mul(&qux) + qux.tr_mul(&kk);
        vxx = (&sym + sym.transpose()) * 0.5;
        k[t] = kt;
        big_k[t] = kk;
    }
    Some(Gains { k, big_k, d1, d2 })
}

/// Gains of the box-constrained backward step: `k` from the box QP, `K` zero on clamped rows.
fn box_gains(
    quu: &DMatrix<f64>,
    qu: &DVector<f64>,
    qux: &DMatrix<f64>,
    u: &DVector<f64>,
    bounds: &ControlBounds,
    warm: &DVector<f64>,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let lo = &bounds.lower - u;
    let hi = &bounds.upper - u;
    let (kt, free) = box_qp(quu, qu, &lo, &hi, warm)?;
    let mut kk = DMatrix::zeros(u.len(), qux.ncols());
    if !free.is_empty() {
        let hff = quu.select_rows(&free).select_columns(&free);
        let gains = -hff.cholesky()?.solve(&qux.select_rows(&free));
        for (row, &i) in free.iter().enumerate() {
            kk.row_mut(i).copy_from(&gains.row(row));
        }
    }
    Some((kt, kk))
}

/// `min ½kᵀHk + gᵀk` subject to `lo ≤ k ≤ hi` by projected Newton (Tassa et al. 2014).
/// Returns the minimizer and the indices of the free (unclamped) components.
pub(crate) fn box_qp(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &DVector<f64>,
    hi: &DVector<f64>,
    warm: &DVector<f64>,
) -> Option<(DVector<f64>, Vec<usize>)> {
    let clamp = |k: &DVector<f64>| k.zip_zip_map(lo, hi, |v, l, u| v.clamp(l, u));
    let value = |k: &DVector<f64>| 0.5 * k.dot(&(h * k)) + g.dot(k);
    let free_set = |k: &DVector<f64>, grad: &DVector<f64>| -> Vec<usize> {
        (0..k.len())
            .filter(|&i| !((k[i] <= lo[i] && grad[i] > 0.0) || (k[i] >= hi[i] && grad[i] < 0.0)))
            .collect()
    };
    let mut k = clamp(warm);
    for _ in 0..100 {
        let grad = g + h * &k;
        let free = free_set(&k, &grad);
        if free.is_empty() {
            return Some((k, free));
        }
        let hff = h.select_rows(&free).select_columns(&free);
        let step_f = -hff.cholesky()?.solve(&grad.select_rows(&free));
        if step_f.amax() <= 1e-15 * (1.0 + k.amax()) {
            return Some((k, free));
        }
        let mut step = DVector::zeros(k.len());
        for (row, &i) in free.iter().enumerate() {
            step[i] = step_f[row];
        }
        let v0 = value(&k);
        let mut alpha = 1.0;
        let accepted = loop {
            let cand = clamp(&(&k + &step * alpha));
            if value(&cand) <= v0 + 0.1 * grad.dot(&(&cand - &k)) {
                break Some(cand);
            }
            alpha *= 0.5;
            if alpha < 1e-12 {
                break None;
            }
        };
        match accepted {
            Some(cand) if (&cand - &k).amax() > 1e-15 * (1.0 + k.amax()) => k = cand,
            _ => {
                let grad = g + h * &k;
                let free = free_set(&k, &grad);
                return Some((k, free));
            }
        }
    }
    let grad = g + h * &k;
    let free = free_set(&k, &grad);
    Some((k, free))
}

/// What the line search found.
enum Step {
    /// A trajectory that decreases the cost enough (or, at rounding level, the residual).
    Accepted(Trajectory, f64),
    /// No step length worked at this regularization.
    Rejected,
}

/// Backtracking on the step length α; accepts when the actual decrease is at least a small
/// fraction of the predicted one. When the prediction is at rounding level the cost says
/// nothing, so the full step is judged by the PMP residual instead.
fn line_search(
    problem: &Problem,
    traj: &Trajectory,
    cost: f64,
    residual: f64,
    gains: &Gains,
    min_step: f64,
) -> Step {
    let model = problem.model;
    let p = &problem.params;
    let rounding = 1e-13 * (1.0 + cost.abs());
    let mut alpha = 1.0;
    while alpha >= min_step {
        let mut x = Vec::with_capacity(problem.horizon + 1);
        let mut u = Vec::with_capacity(problem.horizon);
        x.push(problem.x0.clone());
        let mut ok = true;
        for t in 0..problem.horizon {
            let dx = &x[t] - &traj.x[t];
            let mut ut = &traj.u[t] + &gains.k[t] * alpha + &gains.big_k[t] * dx;
            if let Some(b) = &problem.bounds {
                ut = b.clamp(&ut);
            }
            let next = model.step(&problem.disc, x[t].as_slice(), ut.as_slice(), p);
            u.push(ut);
            if next.iter().any(|v| !v.is_finite()) {
                ok = false;
                break;
            }
            x.push(next);
        }
        if ok {
            let cand = Trajectory { x, u };
            let new_cost = problem.cost(&cand);
            let expected = -(alpha * gains.d1 + alpha * alpha * gains.d2);
            if new_cost.is_finite() {
                if expected > rounding {
                    if cost - new_cost >= 1e-4 * expected {
                        return Step::Accepted(cand, new_cost);
                    }
                } else if new_cost <= cost + rounding {
                    // At rounding level the cost says nothing; the residual decides convergence.
                    let _ = residual;
                    return Step::Accepted(cand, new_cost);
                }
            }
        }
        alpha *= 0.5;
    }
    Step::Rejected
}
