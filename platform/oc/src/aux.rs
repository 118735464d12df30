//! The auxiliary control system of PDP: derivatives of trajectories with respect to θ.
//!
//! * [`optimal_sensitivity`] — IOC mode: `∂ξ*/∂θ` of an optimal trajectory, by solving the LQR
//!   whose PMP conditions are the differentiated PMP conditions (thesis Lemma 3.6.1, Alg. 3).
//! * [`rollout_sensitivity`] — SysID mode: `X_{t+1} = F_t X_t + E_t` under fixed inputs.
//! * [`closed_loop_sensitivity`] — control mode: `X_{t+1} = F_t X_t + G_t U_t`,
//!   `U_t = π_x X_t + π_θ` through a parameterized policy.
//!
//! All r parameter columns are carried at once; cost and memory are linear in T.

use crate::ddp::Solution;
use crate::derivs::{FinalDerivs, StageDerivs};
use crate::error::{OcError, OcResult};
use crate::policy::DynPolicy;
use crate::problem::{check_len, Problem, Trajectory};
use nalgebra::{DMatrix, DVector};

/// `X_t = ∂x_t/∂θ` (n×r, t = 0..T) and `U_t = ∂u_t/∂θ` (m×r, t = 0..T−1).
#[derive(Clone, Debug)]
pub struct Sensitivity {
    /// State sensitivities, T+1 matrices.
    pub dx: Vec<DMatrix<f64>>,
    /// Control sensitivities, T matrices.
    pub du: Vec<DMatrix<f64>>,
}

impl Sensitivity {
    /// The chain rule `dL/dθ = Σ_t (∂L/∂x_t) X_t + Σ_t (∂L/∂u_t) U_t` for a loss whose
    /// gradients along the trajectory are `dl_dx` (T+1 vectors) and `dl_du` (T vectors).
    pub fn chain(&self, dl_dx: &[DVector<f64>], dl_du: &[DVector<f64>]) -> DVector<f64> {
        let r = self.dx[0].ncols();
        let mut g = DVector::zeros(r);
        for (x, l) in self.dx.iter().zip(dl_dx) {
            g += x.tr_mul(l);
        }
        for (u, l) in self.du.iter().zip(dl_du) {
            g += u.tr_mul(l);
        }
        g
    }
}

/// The coefficient matrices of the auxiliary control system along an optimal trajectory:
/// stage `t` holds `F_t, G_t, E_t` and the Hamiltonian blocks with `λ_{t+1}`.
#[derive(Clone, Debug)]
pub struct AuxiliarySystem {
    /// One entry per stage t = 0..T−1.
    pub stages: Vec<StageDerivs>,
    /// `h_xx`, `h_xθ` at `x_T`.
    pub terminal: FinalDerivs,
}

impl AuxiliarySystem {
    /// Builds the system along `sol` for the parameters `wrt` (indices into θ).
    pub fn along(problem: &Problem, sol: &Solution, wrt: &[usize]) -> OcResult<Self> {
        let (model, p, horizon) = (problem.model, &problem.params, problem.horizon);
        if let Some(b) = &problem.bounds {
            for (t, u) in sol.traj.u.iter().enumerate() {
                let tight = |a: f64, b: f64| (a - b).abs() <= 1e-10 * (1.0 + b.abs());
                if (0..u.len()).any(|i| tight(u[i], b.lower[i]) || tight(u[i], b.upper[i])) {
                    return Err(OcError::ActiveBound { step: t });
                }
            }
        }
        let stages = (0..horizon)
            .map(|t| {
                let (x, u) = (sol.traj.x[t].as_slice(), sol.traj.u[t].as_slice());
                model.stage_derivs(&problem.disc, x, u, p, sol.costate[t].as_slice(), wrt)
            })
            .collect();
        let terminal = model.final_derivs(sol.traj.x[horizon].as_slice(), p, wrt);
        Ok(Self { stages, terminal })
    }

    /// Solves the LQR by one backward Riccati sweep and one forward sweep (thesis Alg. 3).
    pub fn solve(&self) -> OcResult<Sensitivity> {
        let horizon = self.stages.len();
        let n = self.terminal.hxx.nrows();
        let r = self.terminal.hxp.ncols();
        let eye = DMatrix::<f64>::identity(n, n);
        // Per stage: K·H_ux, K·H_uθ, K·Gᵀ with K = H_uu⁻¹, and A, R, M.
        struct Pre {
            k_hux: DMatrix<f64>,
            k_hup: DMatrix<f64>,
            k_gt: DMatrix<f64>,
            a: DMatrix<f64>,
            rr: DMatrix<f64>,
            mm: DMatrix<f64>,
        }
        let mut pre = Vec::with_capacity(horizon);
        for (t, s) in self.stages.iter().enumerate() {
            let lu = s.huu.clone().lu();
            let singular = || OcError::Singular {
                what: "H_uu".into(),
                step: t,
            };
            let k_hux = lu.solve(&s.hxu.transpose()).ok_or_else(singular)?;
            let k_hup = lu.solve(&s.hup).ok_or_else(singular)?;
            let k_gt = lu.solve(&s.fu.transpose()).ok_or_else(singular)?;
            let a = &s.fx - &s.fu * &k_hux;
            let rr = &s.fu * &k_gt;
            let mm = &s.fp - &s.fu * &k_hup;
            pre.push(Pre {
                k_hux,
                k_hup,
                k_gt,
                a,
                rr,
                mm,
            });
        }
        // Backward: p_next[t] = P_{t+1}, w_next[t] = W_{t+1}, s_inv[t] = S_t.
        let mut p_next = vec![DMatrix::zeros(0, 0); horizon];
        let mut w_next = vec![DMatrix::zeros(0, 0); horizon];
        let mut s_mat = vec![DMatrix::zeros(0, 0); horizon];
        let mut pp = self.terminal.hxx.clone();
        let mut ww = self.terminal.hxp.clone();
        for t in (0..horizon).rev() {
            let (s, q) = (&self.stages[t], &pre[t]);
            let st = (&eye + &pp * &q.rr)
                .try_inverse()
                .ok_or(OcError::Singular {
                    what: "I + P R".into(),
                    step: t,
                })?;
            let at_s = q.a.tr_mul(&st);
            let p_t = &s.hxx - &s.hxu * &q.k_hux + &at_s * &pp * &q.a;
            let w_t = &at_s * (&ww + &pp * &q.mm) + (&s.hxp - &s.hxu * &q.k_hup);
            p_next[t] = std::mem::replace(&mut pp, p_t);
            w_next[t] = std::mem::replace(&mut ww, w_t);
            s_mat[t] = st;
        }
        // Forward from X_0 = 0.
        let mut dx = Vec::with_capacity(horizon + 1);
        let mut du = Vec::with_capacity(horizon);
        dx.push(DMatrix::zeros(n, r));
        for t in 0..horizon {
            let (s, q) = (&self.stages[t], &pre[t]);
            let xt = &dx[t];
            let lam = &s_mat[t] * (&p_next[t] * (&q.a * xt + &q.mm) + &w_next[t]);
            let ut = -(&q.k_hux * xt + &q.k_hup + &q.k_gt * lam);
            let next = &s.fx * xt + &s.fu * &ut + &s.fp;
            du.push(ut);
            dx.push(next);
        }
        if dx
            .iter()
            .chain(&du)
            .any(|m| m.iter().any(|v| !v.is_finite()))
        {
            return Err(OcError::NonFinite {
                what: "trajectory sensitivity".into(),
                step: 0,
            });
        }
        Ok(Sensitivity { dx, du })
    }
}

/// `∂ξ*/∂θ_wrt` of the optimal trajectory `sol` of `problem` (IOC mode).
pub fn optimal_sensitivity(
    problem: &Problem,
    sol: &Solution,
    wrt: &[usize],
) -> OcResult<Sensitivity> {
    AuxiliarySystem::along(problem, sol, wrt)?.solve()
}

/// Rolls out `controls` and returns the trajectory with `∂x/∂θ_wrt` (SysID mode; `U_t = 0`).
pub fn rollout_sensitivity(
    problem: &Problem,
    controls: &[DVector<f64>],
    wrt: &[usize],
) -> OcResult<(Trajectory, Sensitivity)> {
    check_len("control sequence", controls.len(), problem.horizon)?;
    let (model, p) = (problem.model, &problem.params);
    let n = problem.x0.len();
    let m = model.info().m();
    let mut x = vec![problem.x0.clone()];
    let mut dx = vec![DMatrix::zeros(n, wrt.len())];
    for (t, u) in controls.iter().enumerate() {
        check_len("control", u.len(), m)?;
        let j = model.stage_jacobian(&problem.disc, x[t].as_slice(), u.as_slice(), p, wrt);
        if j.f.iter().any(|v| !v.is_finite()) {
            return Err(OcError::NonFinite {
                what: "state".into(),
                step: t + 1,
            });
        }
        dx.push(&j.fx * &dx[t] + &j.fp);
        x.push(j.f);
    }
    let du = vec![DMatrix::zeros(m, wrt.len()); problem.horizon];
    Ok((
        Trajectory {
            x,
            u: controls.to_vec(),
        },
        Sensitivity { dx, du },
    ))
}

/// A closed-loop rollout under `policy` with the control cost and its exact gradient.
#[derive(Clone, Debug)]
pub struct PolicyRollout {
    /// The trajectory the policy produces.
    pub traj: Trajectory,
    /// Its total cost `Σ c + h` (the control loss).
    pub cost: f64,
    /// `dcost/dθ_policy`.
    pub gradient: DVector<f64>,
    /// `∂x/∂θ`, `∂u/∂θ` through the closed loop.
    pub sensitivity: Sensitivity,
}

/// Rolls out `u_t = π(t, x_t, θ)` and differentiates the control cost through the closed loop
/// (control/planning mode): `X_{t+1} = F_t X_t + G_t (π_x X_t + π_θ)`. Control bounds of the
/// problem are ignored here: the policy's output is applied as it is.
pub fn closed_loop_sensitivity(
    problem: &Problem,
    policy: &dyn DynPolicy,
    theta: &[f64],
) -> OcResult<PolicyRollout> {
    let (model, p) = (problem.model, &problem.params);
    let info = model.info();
    check_len("policy state dimension", policy.state_dim(), info.n())?;
    check_len("policy control dimension", policy.control_dim(), info.m())?;
    check_len("policy parameters", theta.len(), policy.param_count())?;
    let (n, r) = (info.n(), theta.len());
    let mut x = vec![problem.x0.clone()];
    let mut u = Vec::with_capacity(problem.horizon);
    let mut dx = vec![DMatrix::zeros(n, r)];
    let mut du = Vec::with_capacity(problem.horizon);
    let mut gradient = DVector::zeros(r);
    let mut cost = 0.0;
    for t in 0..problem.horizon {
        let pj = policy.jacobian(t, x[t].as_slice(), theta);
        // Bounds are not applied: clamping would make the loop non-differentiable.
        let ut = pj.u.clone();
        let j = model.stage_jacobian(&problem.disc, x[t].as_slice(), ut.as_slice(), p, &[]);
        if !j.cost.is_finite() || j.f.iter().any(|v| !v.is_finite()) {
            return Err(OcError::NonFinite {
                what: "closed-loop state".into(),
                step: t + 1,
            });
        }
        let dut = &pj.ux * &dx[t] + &pj.up;
        gradient += dx[t].tr_mul(&j.cx) + dut.tr_mul(&j.cu);
        cost += j.cost;
        dx.push(&j.fx * &dx[t] + &j.fu * &dut);
        du.push(dut);
        u.push(ut);
        x.push(j.f);
    }
    let horizon = problem.horizon;
    let fin = model.final_derivs(x[horizon].as_slice(), p, &[]);
    gradient += dx[horizon].tr_mul(&fin.hx);
    cost += fin.cost;
    Ok(PolicyRollout {
        traj: Trajectory { x, u },
        cost,
        gradient,
        sensitivity: Sensitivity { dx, du },
    })
}
