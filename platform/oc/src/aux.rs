//! The auxiliary control system of PDP: derivatives of trajectories with respect to θ.
//!
//! * [`optimal_sensitivity`] — IOC mode: `∂ξ*/∂θ` of an optimal trajectory, by solving the LQR
//!   whose PMP conditions are the differentiated PMP conditions (thesis Lemma 3.6.1, Alg. 3).
//! * [`rollout_sensitivity`] — SysID mode: `X_{t+1} = F_t X_t + E_t` under fixed inputs.
//! * [`closed_loop_sensitivity`] — control mode: `X_{t+1} = F_t X_t + G_t U_t`,
//!   `U_t = π_x X_t + π_θ` through a parameterized policy.
//!
//! All r parameter columns are carried at once; cost and memory are linear in T.

use crate::ddp::{param_blocks_along, Solution, Solved};
use crate::derivs::{ExpansionOrder, FinalDerivs, ParamBlocks, StageDerivs, StageExpansion};
use crate::error::{OcError, OcResult};
use crate::policy::DynPolicy;
use crate::problem::{check_len, Problem, Trajectory};
use nalgebra::{Cholesky, DMatrix, DVector};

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

    /// The controls `u_t + U_t Δθ`: to first order, the optimal controls after the parameter
    /// step `step` (= Δθ over the `wrt` columns) from the optimum `u` these sensitivities are
    /// of — a warm start for the next solve that is O(‖Δθ‖²) from its optimum.
    pub fn predict_controls(&self, u: &[DVector<f64>], step: &DVector<f64>) -> Vec<DVector<f64>> {
        u.iter()
            .zip(&self.du)
            .map(|(u, du)| u + du * step)
            .collect()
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
    /// Builds the system along `sol` for the parameters `wrt` (indices into θ): one
    /// second-order pass over `z = (x, u)` and one hyper-dual pass for the θ-blocks.
    pub fn along(problem: &Problem, sol: &Solution, wrt: &[usize]) -> OcResult<Self> {
        Self::check(problem, sol)?;
        let (model, p, horizon) = (problem.model, &problem.params, problem.horizon);
        let info = model.info();
        let (xs, us) = (&sol.traj.x[..horizon], &sol.traj.u[..]);
        let mut exp = vec![StageExpansion::zeros(info.n(), info.m()); horizon];
        model.stage_expansions(&problem.disc, xs, us, p, ExpansionOrder::Exact, &mut exp);
        let blocks = param_blocks_along(problem, &sol.traj, &sol.costate, wrt);
        Ok(Self::from_expansion(problem, sol, &exp, blocks, wrt))
    }

    /// [`AuxiliarySystem::along`] for a solution whose exact expansion (and maybe θ-blocks) is
    /// at hand.
    pub fn of(solved: &Solved, wrt: &[usize]) -> OcResult<Self> {
        let (problem, sol) = (solved.problem, &solved.solution);
        Self::check(problem, sol)?;
        let blocks = match &solved.blocks {
            Some((made_for, blocks)) if made_for == wrt => blocks.clone(),
            _ => param_blocks_along(problem, &sol.traj, &sol.costate, wrt),
        };
        Ok(Self::from_expansion(
            problem,
            sol,
            &solved.expansion,
            blocks,
            wrt,
        ))
    }

    /// Errors when `sol` does not fit `problem` or touches a control bound (where the
    /// differentiated PMP conditions of the unconstrained problem do not hold).
    fn check(problem: &Problem, sol: &Solution) -> OcResult<()> {
        if let Some(b) = &problem.bounds {
            for (t, u) in sol.traj.u.iter().enumerate() {
                let tight = |a: f64, b: f64| (a - b).abs() <= 1e-10 * (1.0 + b.abs());
                if (0..u.len()).any(|i| tight(u[i], b.lower[i]) || tight(u[i], b.upper[i])) {
                    return Err(OcError::ActiveBound { step: t });
                }
            }
        }
        check_len("solution horizon", sol.traj.u.len(), problem.horizon)?;
        check_len("solution costates", sol.costate.len(), problem.horizon)
    }

    /// The system from the exact expansions `exp` at `sol` and its θ-blocks `blocks`.
    pub(crate) fn from_expansion(
        problem: &Problem,
        sol: &Solution,
        exp: &[StageExpansion],
        blocks: Vec<ParamBlocks>,
        wrt: &[usize],
    ) -> Self {
        let (model, p, horizon) = (problem.model, &problem.params, problem.horizon);
        let info = model.info();
        let (n, m) = (info.n(), info.m());
        let mut h = DMatrix::zeros(n + m, n + m);
        // Borrowed: the expansions' dynamics Hessians (n(n+m)² numbers a stage) stay where
        // they are; copying them was a tenth of a rocket's learning iteration.
        let stages = exp
            .iter()
            .zip(blocks)
            .zip(&sol.costate)
            .map(|((e, b), lam)| {
                e.hamiltonian_hessian_into(Some(lam), &mut h);
                StageDerivs {
                    f: e.f.clone(),
                    cost: e.cost,
                    fx: e.fx.clone(),
                    fu: e.fu.clone(),
                    fp: b.fp,
                    cx: e.cx.clone(),
                    cu: e.cu.clone(),
                    hxx: h.view((0, 0), (n, n)).into_owned(),
                    hxu: h.view((0, n), (n, m)).into_owned(),
                    huu: h.view((n, n), (m, m)).into_owned(),
                    hxp: b.hxp,
                    hup: b.hup,
                }
            })
            .collect();
        let terminal = model.final_derivs(sol.traj.x[horizon].as_slice(), p, wrt);
        Self { stages, terminal }
    }

    /// Solves the LQR by one backward Riccati sweep and one forward sweep (thesis Alg. 3).
    pub fn solve(&self) -> OcResult<Sensitivity> {
        let mut ws = RiccatiWorkspace::for_system(self);
        self.solve_into(&mut ws)?;
        Ok(ws.out)
    }

    /// [`AuxiliarySystem::solve`] into a workspace made by [`RiccatiWorkspace::for_system`]; the
    /// result is [`RiccatiWorkspace::sensitivity`]. Allocates nothing while every
    /// `Q_uu = H_uu + GᵀP G` is positive definite (always near a strict local optimum);
    /// otherwise that stage falls back to an LU factorization, which allocates.
    ///
    /// The sweep is the LQR form of the differentiated PMP conditions (thesis (3.13)):
    /// `Λ_t = P_t X_t + W_t` backward from `P_T = h_xx`, `W_T = h_xθ`, with
    /// `Q_xx = H_xx + FᵀP F`, `Q_ux = H_ux + GᵀP F`, `Q_uu = H_uu + GᵀP G`,
    /// `q_x = H_xθ + Fᵀ(P E + W)`, `q_u = H_uθ + Gᵀ(P E + W)`, `U_t = K_t X_t + k_t` with
    /// `K_t = −Q_uu⁻¹Q_ux`, `k_t = −Q_uu⁻¹q_u`, `P_t = Q_xx + Q_uxᵀK_t`, `W_t = q_x + Q_uxᵀk_t`;
    /// then forward from `X_0 = 0`.
    pub fn solve_into(&self, ws: &mut RiccatiWorkspace) -> OcResult<()> {
        self.sweep(ws, Indefinite::Solve)
    }

    /// [`AuxiliarySystem::solve`], doing what `indefinite` says at a `Q_uu` that is not
    /// positive definite.
    pub(crate) fn solve_requiring(&self, indefinite: Indefinite) -> OcResult<Sensitivity> {
        let mut ws = RiccatiWorkspace::for_system(self);
        self.sweep(&mut ws, indefinite)?;
        Ok(ws.out)
    }

    fn sweep(&self, ws: &mut RiccatiWorkspace, indefinite: Indefinite) -> OcResult<()> {
        let horizon = self.stages.len();
        let (n, r) = (self.terminal.hxx.nrows(), self.terminal.hxp.ncols());
        let m = self.stages.first().map_or(0, |s| s.huu.nrows());
        if ws.gain_x.len() != horizon || ws.pp.nrows() != n || ws.ww.ncols() != r {
            return Err(OcError::Dimension {
                what: "Riccati workspace".into(),
                got: ws.gain_x.len(),
                expected: horizon,
            });
        }
        let w = ws;
        w.pp.copy_from(&self.terminal.hxx);
        w.ww.copy_from(&self.terminal.hxp);
        for t in (0..horizon).rev() {
            let s = &self.stages[t];
            w.pf.gemm(1.0, &w.pp, &s.fx, 0.0);
            w.pg.gemm(1.0, &w.pp, &s.fu, 0.0);
            w.pe.copy_from(&w.ww);
            w.pe.gemm(1.0, &w.pp, &s.fp, 1.0);
            w.qxx.copy_from(&s.hxx);
            w.qxx.gemm_tr(1.0, &s.fx, &w.pf, 1.0);
            w.qux.tr_copy_from(&s.hxu);
            w.qux.gemm_tr(1.0, &s.fu, &w.pf, 1.0);
            w.quu.copy_from(&s.huu);
            w.quu.gemm_tr(1.0, &s.fu, &w.pg, 1.0);
            w.qx.copy_from(&s.hxp);
            w.qx.gemm_tr(1.0, &s.fx, &w.pe, 1.0);
            w.qu.copy_from(&s.hup);
            w.qu.gemm_tr(1.0, &s.fu, &w.pe, 1.0);
            let (kx, kf) = (&mut w.gain_x[t], &mut w.gain_f[t]);
            kx.copy_from(&w.qux);
            kf.copy_from(&w.qu);
            let mut storage = w.chol.take().expect("Cholesky storage is in place");
            storage.copy_from(&w.quu);
            let chol = Cholesky::new_unchecked(storage);
            let l = chol.l_dirty();
            if (0..m).all(|i| l[(i, i)].is_finite() && l[(i, i)] > 0.0) {
                chol.solve_mut(kx);
                chol.solve_mut(kf);
            } else if let Indefinite::Refuse { iteration } = indefinite {
                w.chol = Some(chol.unpack_dirty());
                return Err(OcError::NotAMinimum { iteration });
            } else {
                let lu = w.quu.clone().lu();
                let singular = || OcError::Singular {
                    what: "Q_uu = H_uu + GᵀP G".into(),
                    step: t,
                };
                // A nearly singular Q_uu (e.g. a control weight scaled towards 0 by a time warp
                // or a non-convex objective) gives gains too large to represent: say so here
                // rather than let them turn the sensitivities non-finite.
                let solved = lu.solve_mut(kx) && lu.solve_mut(kf);
                if !(solved && kx.iter().chain(kf.iter()).all(|v| v.is_finite())) {
                    w.chol = Some(chol.unpack_dirty());
                    return Err(singular());
                }
            }
            w.chol = Some(chol.unpack_dirty());
            kx.neg_mut();
            kf.neg_mut();
            w.pp.copy_from(&w.qxx);
            w.pp.gemm_tr(1.0, &w.qux, kx, 1.0);
            w.ww.copy_from(&w.qx);
            w.ww.gemm_tr(1.0, &w.qux, kf, 1.0);
        }
        let out = &mut w.out;
        out.dx[0].fill(0.0);
        for t in 0..horizon {
            let s = &self.stages[t];
            let (done, next) = out.dx.split_at_mut(t + 1);
            let (xt, next) = (&done[t], &mut next[0]);
            let ut = &mut out.du[t];
            ut.copy_from(&w.gain_f[t]);
            ut.gemm(1.0, &w.gain_x[t], xt, 1.0);
            next.copy_from(&s.fp);
            next.gemm(1.0, &s.fx, xt, 1.0);
            next.gemm(1.0, &s.fu, ut, 1.0);
        }
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        if let Some(t) =
            (0..=horizon).find(|&t| !finite(&out.dx[t]) || (t < horizon && !finite(&out.du[t])))
        {
            return Err(OcError::Invalid {
                what: "trajectory sensitivity".into(),
                reason: format!("it overflows from step {t}: the auxiliary system is too ill-conditioned there (Q_uu = H_uu + GᵀP G nearly singular)"),
            });
        }
        Ok(())
    }
}

/// What the Riccati sweep does at a stage whose `Q_uu` is not positive definite.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Indefinite {
    /// Solves with it by LU: the sensitivity of a stationary point that is not a minimum.
    Solve,
    /// Fails with [`OcError::NotAMinimum`] at this solver iteration: the sweep checks that a
    /// stationary point is a minimum.
    Refuse { iteration: usize },
}

/// Storage of one Riccati solve of an [`AuxiliarySystem`]: gains, temporaries and the result.
/// Made once per solve (or reused across solves of the same size).
#[derive(Clone, Debug)]
pub struct RiccatiWorkspace {
    gain_x: Vec<DMatrix<f64>>,
    gain_f: Vec<DMatrix<f64>>,
    pp: DMatrix<f64>,
    ww: DMatrix<f64>,
    pf: DMatrix<f64>,
    pg: DMatrix<f64>,
    pe: DMatrix<f64>,
    qxx: DMatrix<f64>,
    qux: DMatrix<f64>,
    quu: DMatrix<f64>,
    qx: DMatrix<f64>,
    qu: DMatrix<f64>,
    chol: Option<DMatrix<f64>>,
    out: Sensitivity,
}

impl RiccatiWorkspace {
    /// Workspace for n states, m controls, r parameter columns and horizon T.
    pub fn new(n: usize, m: usize, r: usize, horizon: usize) -> Self {
        Self {
            gain_x: vec![DMatrix::zeros(m, n); horizon],
            gain_f: vec![DMatrix::zeros(m, r); horizon],
            pp: DMatrix::zeros(n, n),
            ww: DMatrix::zeros(n, r),
            pf: DMatrix::zeros(n, n),
            pg: DMatrix::zeros(n, m),
            pe: DMatrix::zeros(n, r),
            qxx: DMatrix::zeros(n, n),
            qux: DMatrix::zeros(m, n),
            quu: DMatrix::zeros(m, m),
            qx: DMatrix::zeros(n, r),
            qu: DMatrix::zeros(m, r),
            chol: Some(DMatrix::zeros(m, m)),
            out: Sensitivity {
                dx: vec![DMatrix::zeros(n, r); horizon + 1],
                du: vec![DMatrix::zeros(m, r); horizon],
            },
        }
    }

    /// Workspace sized for `system`.
    pub fn for_system(system: &AuxiliarySystem) -> Self {
        let n = system.terminal.hxx.nrows();
        let r = system.terminal.hxp.ncols();
        let m = system.stages.first().map_or(0, |s| s.huu.nrows());
        Self::new(n, m, r, system.stages.len())
    }

    /// The sensitivities of the last [`AuxiliarySystem::solve_into`].
    pub fn sensitivity(&self) -> &Sensitivity {
        &self.out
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

impl Solved<'_> {
    /// `∂ξ*/∂θ_wrt` of the solution (IOC mode), like [`optimal_sensitivity`] but from the
    /// solver's own last expansion; the one a near solve made while checking its solution
    /// ([`crate::solve_for_sensitivity_near`]) when it is for the same `wrt`.
    pub fn sensitivity(&self, wrt: &[usize]) -> OcResult<Sensitivity> {
        match &self.sensitivity {
            Some((made_for, sens)) if made_for == wrt => Ok(sens.clone()),
            _ => AuxiliarySystem::of(self, wrt)?.solve(),
        }
    }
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
        let j = model.stage_jacobian(
            &problem.disc,
            problem.disc.stage(t),
            x[t].as_slice(),
            u.as_slice(),
            p,
            wrt,
        );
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
        let j = model.stage_jacobian(
            &problem.disc,
            problem.disc.stage(t),
            x[t].as_slice(),
            ut.as_slice(),
            p,
            &[],
        );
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
