//! Differential dynamic programming (and its Gauss–Newton cousin iLQR) with box-bounded
//! controls, backtracking line search and adaptive regularization.

use crate::aux::{AuxiliarySystem, Indefinite, Sensitivity};
use crate::derivs::{ExpansionOrder, ParamBlocks, StageExpansion};
use crate::error::{OcError, OcResult};
use crate::pmp::costates_into;
use crate::problem::{ControlBounds, Problem, Trajectory};
use nalgebra::allocator::Allocator;
use nalgebra::{
    Cholesky, Const, DMatrix, DVector, DefaultAllocator, Dim, Dyn, IsContiguous, Matrix, OMatrix,
    OVector, RawStorage, U1,
};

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
    /// With [`Hessian::Exact`]: iterates are expanded to first order in the dynamics and take
    /// Gauss–Newton steps until an iterate's scaled PMP residual is at most this, then every
    /// later one takes exact DDP steps (so the quadratic convergence and the exact expansion
    /// of the returned trajectory come at the end, the cheap steps far from the optimum). A
    /// warm start (`warm` given) is exact from its first iteration. `f64::INFINITY`: exact
    /// throughout. Ignored with [`Hessian::GaussNewton`].
    pub exact_below: f64,
}

impl Default for DdpOptions {
    fn default() -> Self {
        Self {
            hessian: Hessian::Exact,
            max_iterations: 1000,
            tolerance: 1e-9,
            mu_init: 1e-9,
            mu_max: 1e10,
            min_step: 1e-6,
            exact_below: 0.1,
        }
    }
}

/// A converged solution with its PMP certificate.
#[derive(Clone, Debug)]
pub struct Solution {
    /// The optimal trajectory.
    pub traj: Trajectory,
    /// Costates `λ_1..λ_T` (`costate[t-1] = λ_t`), from the closed-loop recursion with the
    /// last step's feedback gains (see [`Solution::pmp_residual`]).
    pub costate: Vec<DVector<f64>>,
    /// Total cost.
    pub cost: f64,
    /// DDP iterations used.
    pub iterations: usize,
    /// Scaled PMP residual of (`traj`, `costate`): the larger of the stationarity residual
    /// `max_t ‖∂H_t/∂u_t‖∞` and the costate equation's defect, each relative to the terms that
    /// cancel in it. The costates follow `λ_t = ∂H_t/∂x_t + K_tᵀ ∂H_t/∂u_t` with the feedback
    /// `K_t` of the last step, so their rounding errors pass through the stable closed loop:
    /// the open-loop recursion `λ_t = ∂H_t/∂x_t` amplifies them by `‖F‖^T` along an unstable
    /// stretch (a swing-up held upright), which left a floor of 1e-5 (pendulum, T = 60) to 1
    /// (cart-pole, T = 200) under any trajectory's residual.
    pub pmp_residual: f64,
}

/// Everything one solve needs, allocated once: the expansions along the current iterate, the
/// costates, the feedback gains, the candidate trajectory of the line search and the
/// temporaries of the backward (Riccati) pass. No iteration allocates beyond this.
pub(crate) struct Workspace {
    /// Second-order expansions along the current trajectory (one per stage).
    pub(crate) exp: Vec<StageExpansion>,
    /// `lambda[t] = λ_{t+1}`.
    lambda: Vec<DVector<f64>>,
    /// `∂H_t/∂u_t`.
    hu: Vec<DVector<f64>>,
    /// Feedforward gains `k_t`.
    pub(crate) k: Vec<DVector<f64>>,
    /// Feedback gains `K_t`.
    big_k: Vec<DMatrix<f64>>,
    /// Expected cost change for step α: `α·d1 + α²·d2`.
    d1: f64,
    d2: f64,
    /// The line-search candidate.
    cand: Trajectory,
    /// Line-search temporaries: `x − x̄` and the integrator's scratch.
    dx: DVector<f64>,
    scratch: Vec<f64>,
    /// Riccati temporaries of models whose sizes have no static instance (see [`backward`]).
    riccati: RiccatiTemps<Dyn, Dyn, Dyn>,
    /// The box QP of bounded problems.
    box_qp: BoxQp,
}

/// Temporaries of one backward step (n states, m controls, z = (x, u), sizes N, M, Z = N + M).
/// The step works on stacked blocks (`F_z = [f_x f_u]`, `Q_zz`, `q_z`): two products per stage
/// instead of one per block.
struct RiccatiTemps<N: Dim, M: Dim, Z: Dim>
where
    DefaultAllocator: RiccatiAllocator<N, M, Z>,
{
    vx: OVector<f64, N>,
    vxx: OMatrix<f64, N, N>,
    /// `F_z = [f_x f_u]` (n×(n+m)).
    fz: OMatrix<f64, N, Z>,
    /// `V_xx F_z`.
    vxx_fz: OMatrix<f64, N, Z>,
    /// `Q_zz = H_zz + F_zᵀ V_xx F_z`.
    qzz: OMatrix<f64, Z, Z>,
    /// `q_z = c_z + F_zᵀ V_x`.
    qz: OVector<f64, Z>,
    /// The control blocks of `q_z` and `Q_zz`.
    qu: OVector<f64, M>,
    qux: OMatrix<f64, M, N>,
    quu: OMatrix<f64, M, M>,
    /// Storage of the Cholesky factor of `Q_uu + μI` (moved in and out, never reallocated).
    chol: Option<OMatrix<f64, M, M>>,
    /// The gains `k`, `K`.
    k: OVector<f64, M>,
    big_k: OMatrix<f64, M, N>,
    /// `Q_uu K + Q_ux` (m×n) and `Q_uu k + q_u` (m).
    quu_k: OMatrix<f64, M, N>,
    quu_kt: OVector<f64, M>,
}

/// The allocations a [`RiccatiTemps`] of sizes N, M, Z needs (stack for static sizes).
trait RiccatiAllocator<N: Dim, M: Dim, Z: Dim>:
    Allocator<N>
    + Allocator<M>
    + Allocator<Z>
    + Allocator<N, N>
    + Allocator<N, Z>
    + Allocator<Z, Z>
    + Allocator<M, N>
    + Allocator<M, M>
{
}
impl<N: Dim, M: Dim, Z: Dim, A> RiccatiAllocator<N, M, Z> for A where
    A: Allocator<N>
        + Allocator<M>
        + Allocator<Z>
        + Allocator<N, N>
        + Allocator<N, Z>
        + Allocator<Z, Z>
        + Allocator<M, N>
        + Allocator<M, M>
{
}

impl<N: Dim, M: Dim, Z: Dim> RiccatiTemps<N, M, Z>
where
    DefaultAllocator: RiccatiAllocator<N, M, Z>,
{
    fn new(n: usize, m: usize) -> Self {
        let (nd, md, zd) = (N::from_usize(n), M::from_usize(m), Z::from_usize(n + m));
        Self {
            vx: OVector::zeros_generic(nd, U1),
            vxx: OMatrix::zeros_generic(nd, nd),
            fz: OMatrix::zeros_generic(nd, zd),
            vxx_fz: OMatrix::zeros_generic(nd, zd),
            qzz: OMatrix::zeros_generic(zd, zd),
            qz: OVector::zeros_generic(zd, U1),
            qu: OVector::zeros_generic(md, U1),
            qux: OMatrix::zeros_generic(md, nd),
            quu: OMatrix::zeros_generic(md, md),
            chol: Some(OMatrix::zeros_generic(md, md)),
            k: OVector::zeros_generic(md, U1),
            big_k: OMatrix::zeros_generic(md, nd),
            quu_k: OMatrix::zeros_generic(md, nd),
            quu_kt: OVector::zeros_generic(md, U1),
        }
    }
}

impl Workspace {
    /// A workspace whose expansions are `exp` when given (a nearby solution's, of the right
    /// sizes), else zeros: a rocket's are 1 MB, not worth allocating to overwrite.
    pub(crate) fn new(problem: &Problem, exp: Option<Vec<StageExpansion>>) -> Self {
        let info = problem.model.info();
        let (n, m, horizon) = (info.n(), info.m(), problem.horizon);
        Self {
            exp: exp.unwrap_or_else(|| vec![StageExpansion::zeros(n, m); horizon]),
            lambda: vec![DVector::zeros(n); horizon],
            hu: vec![DVector::zeros(m); horizon],
            k: vec![DVector::zeros(m); horizon],
            big_k: vec![DMatrix::zeros(m, n); horizon],
            d1: 0.0,
            d2: 0.0,
            cand: Trajectory {
                x: vec![DVector::zeros(n); horizon + 1],
                u: vec![DVector::zeros(m); horizon],
            },
            dx: DVector::zeros(n),
            scratch: vec![0.0; 4 * n],
            riccati: RiccatiTemps::new(n, m),
            box_qp: BoxQp::new(n, m),
        }
    }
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

/// The lowest-cost iterate an observed solve has shown: what a solve that stalls (an iteration
/// cap, a failed line search) leaves to look at. Feed it every [`Iterate`] of
/// [`solve_observed`].
#[derive(Clone, Debug, Default)]
pub struct BestIterate {
    /// Its trajectory (`None` before the first iterate).
    pub traj: Option<Trajectory>,
    /// Its cost.
    pub cost: f64,
    /// Its scaled PMP residual.
    pub residual: f64,
    /// Its iteration number.
    pub iteration: usize,
}

impl BestIterate {
    /// Keeps `it` if it costs less than the best so far (copied into the kept trajectory's
    /// storage: no allocation after the first).
    pub fn observe(&mut self, it: &Iterate) {
        if self.traj.is_none() || it.cost < self.cost {
            match &mut self.traj {
                Some(kept) => {
                    let pairs = kept.x.iter_mut().zip(&it.traj.x);
                    pairs.for_each(|(a, b)| a.copy_from(b));
                    let pairs = kept.u.iter_mut().zip(&it.traj.u);
                    pairs.for_each(|(a, b)| a.copy_from(b));
                }
                None => self.traj = Some(it.traj.clone()),
            }
            self.cost = it.cost;
            self.residual = it.residual;
            self.iteration = it.iteration;
        }
    }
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
///
/// Each iteration expands the stages once (second order, no θ directions); the costates, the
/// exact and the Gauss–Newton backward passes at every regularization all reuse that expansion.
pub fn solve_observed(
    problem: &Problem,
    warm: Option<&[DVector<f64>]>,
    opts: &DdpOptions,
    observe: &mut dyn FnMut(&Iterate),
) -> OcResult<Solution> {
    Ok(solve_expanded(problem, warm, None, opts, observe)?.solution)
}

/// A [`Solution`] of a problem together with the exact second-order expansion of the stages
/// at it — the expansion the solver's last iteration made — so that differentiating the
/// solution ([`Solved::sensitivity`], the auxiliary system) does not expand the stages again.
/// It borrows the problem it solves, so it cannot be differentiated against another one.
pub struct Solved<'p> {
    /// The problem solved.
    pub problem: &'p Problem<'p>,
    /// The solution.
    pub solution: Solution,
    /// Exact expansions at `solution.traj` (one per stage, `fzz` included).
    pub(crate) expansion: Vec<StageExpansion>,
    /// The θ-blocks at `solution.traj` for these parameter indices, when the solve made them
    /// beside its last expansion ([`solve_for_sensitivity_near`]).
    pub(crate) blocks: Option<(Vec<usize>, Vec<ParamBlocks>)>,
    /// The sensitivity to these parameter indices, when the solve made it to check its
    /// solution ([`solve_for_sensitivity_near`]).
    pub(crate) sensitivity: Option<(Vec<usize>, Sensitivity)>,
}

/// [`solve`], keeping the exact expansion at the solution for its differentiation: the
/// forward half of a PDP step. When the last iteration expanded the dynamics to first order
/// only (a cold solve that converged in its Gauss–Newton phase), the dynamics Hessians are
/// added here.
pub fn solve_for_sensitivity<'p>(
    problem: &'p Problem<'p>,
    warm: Option<&[DVector<f64>]>,
    opts: &DdpOptions,
) -> OcResult<Solved<'p>> {
    sensitivity_ready(
        problem,
        solve_expanded(problem, warm, None, opts, &mut |_| {})?,
        None,
    )
}

/// [`solve_for_sensitivity`] of a problem near one solved before — the next θ of a learning
/// loop — with that solution's [`Curvature`].
///
/// Its cost and dynamics Hessians stand in for the current ones: each iteration expands the
/// stages to first order only (`n + m` dual passes instead of `(n+m)(n+m+1)/2` hyper-dual
/// ones) and takes an inexact Newton step, whose error is O(the distance between the two
/// problems' trajectories), so from a warm start O(Δθ²) away a step or two reach the
/// tolerance. The residual test uses the exact first-order terms, so the solution meets the
/// same tolerance as [`solve_for_sensitivity`]'s, and its expansion is made exact at the end.
/// A stationary point reached so is accepted only if the exact backward pass there finds
/// every `Q_uu` positive definite (a minimum, not a saddle the borrowed curvature hid), else
/// the solve fails with [`OcError::NotAMinimum`] — solve again with
/// [`solve_for_sensitivity`]. That backward pass is the Riccati sweep of the auxiliary system
/// (the two recursions are the same at a solution), so the sensitivity to the parameters `wrt`
/// comes with the check and [`Solved::sensitivity`] returns it. After [`NEAR_ITERATIONS`]
/// iterations without convergence, or when the curvature is of other sizes, the solve goes on
/// as [`solve_for_sensitivity`] does.
///
/// The θ-blocks of `wrt` at the solution (what the auxiliary system needs beside the
/// expansion) are made alongside that exact expansion, on a second thread of the caller's
/// rayon pool when it has one (else after it): a learning loop with a single demonstration and
/// two cores keeps both busy there.
pub fn solve_for_sensitivity_near<'p>(
    problem: &'p Problem<'p>,
    warm: Option<&[DVector<f64>]>,
    near: Curvature,
    opts: &DdpOptions,
    wrt: &[usize],
) -> OcResult<Solved<'p>> {
    let solved = solve_expanded(problem, warm, Some((near, wrt)), opts, &mut |_| {})?;
    sensitivity_ready(problem, solved, Some(wrt))
}

/// Iterations [`solve_for_sensitivity_near`] takes with a nearby solution's curvature before
/// it expands exactly.
pub const NEAR_ITERATIONS: usize = 6;

/// The second-order terms (cost and dynamics Hessians) of a solution's expansion, kept to
/// start the solve of a nearby problem ([`solve_for_sensitivity_near`]).
pub struct Curvature(Vec<StageExpansion>);

impl Solved<'_> {
    /// The solution and the curvature of its (exact) expansion.
    pub fn into_parts(self) -> (Solution, Curvature) {
        (self.solution, Curvature(self.expansion))
    }
}

/// A solve's result with its expansion made exact, and with the θ-blocks of `wrt` (made
/// beside that expansion) when the solve has not made the sensitivity to them.
fn sensitivity_ready<'p>(
    problem: &'p Problem<'p>,
    expanded: Expanded,
    wrt: Option<&[usize]>,
) -> OcResult<Solved<'p>> {
    let Expanded {
        solution,
        mut expansion,
        exact,
        sensitivity,
    } = expanded;
    let wrt_vec = || wrt.unwrap_or_default().to_vec();
    if let Some(sens) = sensitivity {
        return Ok(Solved {
            problem,
            solution,
            expansion,
            blocks: None,
            sensitivity: Some((wrt_vec(), sens)),
        });
    }
    let traj = &solution.traj;
    let (model, p) = (problem.model, &problem.params);
    let (_, blocks) = beside(
        || {
            if !exact {
                // The last iteration expanded the solution to first order (or Gauss–Newton).
                let order = ExpansionOrder::Hessians;
                model.stage_expansions(&problem.disc, &traj.x, &traj.u, p, order, &mut expansion);
            }
        },
        || wrt.map(|wrt| param_blocks_along(problem, traj, &solution.costate, wrt)),
    );
    Ok(Solved {
        problem,
        solution,
        expansion,
        blocks: blocks.map(|b| (wrt_vec(), b)),
        sensitivity: None,
    })
}

/// `(a(), b())`: on two threads of the caller's rayon pool when it has more than one, else
/// one after the other — outside any pool too, rather than a hop into rayon's global pool
/// (whose wake-up costs more than the work saved at these sizes).
fn beside<RA: Send, RB: Send>(
    a: impl FnOnce() -> RA + Send,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    if rayon::current_thread_index().is_some() && rayon::current_num_threads() > 1 {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

/// The θ-blocks of `wrt` along `traj` with costates `lambda` (λ_{t+1} for stage t).
pub(crate) fn param_blocks_along(
    problem: &Problem,
    traj: &Trajectory,
    lambda: &[DVector<f64>],
    wrt: &[usize],
) -> Vec<ParamBlocks> {
    let (model, horizon) = (problem.model, problem.horizon);
    let (n, m) = (model.info().n(), model.info().m());
    let mut blocks = vec![ParamBlocks::zeros(n, m, wrt.len()); horizon];
    if !wrt.is_empty() {
        let (xs, us) = (&traj.x[..horizon], &traj.u[..]);
        let p = &problem.params;
        model.param_blocks(&problem.disc, xs, us, p, lambda, wrt, &mut blocks);
    }
    blocks
}

/// What [`solve_expanded`] returns.
struct Expanded {
    solution: Solution,
    /// The expansion at the solution.
    expansion: Vec<StageExpansion>,
    /// Whether that expansion is exact.
    exact: bool,
    /// The sensitivity to the parameters `near` named, when the solve made it.
    sensitivity: Option<Sensitivity>,
}

/// The solver, its first iterations with the curvature `near.0` when given. A solution reached
/// with that borrowed curvature is expanded exactly (with the θ-blocks of the parameters
/// `near.1` beside it), and the auxiliary system's Riccati sweep there both checks that it is a
/// minimum and gives the sensitivity to those parameters.
fn solve_expanded(
    problem: &Problem,
    warm: Option<&[DVector<f64>]>,
    near: Option<(Curvature, &[usize])>,
    opts: &DdpOptions,
    observe: &mut dyn FnMut(&Iterate),
) -> OcResult<Expanded> {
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
    let (model, p, horizon) = (problem.model, &problem.params, problem.horizon);
    let (n, m) = (model.info().n(), model.info().m());
    let exact_mode = opts.hessian == Hessian::Exact;
    let fits = |c: &Curvature| {
        let sizes = |e: &StageExpansion| e.fx.shape() == (n, n) && e.fu.shape() == (n, m);
        c.0.len() == horizon && c.0.iter().all(sizes)
    };
    let (near, wrt) = match near {
        Some((c, wrt)) if fits(&c) => (Some(c.0), wrt),
        _ => (None, &[][..]),
    };
    let mut reuse = near.is_some();
    let mut ws = Workspace::new(problem, near);
    let mut exact = !reuse && exact_mode && (warm.is_some() || opts.exact_below >= f64::INFINITY);
    for iteration in 0..=opts.max_iterations {
        if reuse && iteration == NEAR_ITERATIONS {
            (reuse, exact) = (false, exact_mode);
        }
        let order = match (reuse, exact) {
            (true, _) => ExpansionOrder::First,
            (false, true) => ExpansionOrder::Exact,
            (false, false) => ExpansionOrder::GaussNewton,
        };
        model.stage_expansions(&problem.disc, &traj.x, &traj.u, p, order, &mut ws.exp);
        let fin = model.final_derivs(traj.x[horizon].as_slice(), p, &[]);
        // After a step, the gains that made it stabilize the closed-loop costate recursion.
        let gains = (iteration > 0).then_some(ws.big_k.as_slice());
        let residual = costates_into(
            problem,
            &traj,
            &ws.exp,
            &fin.hx,
            gains,
            &mut ws.lambda,
            &mut ws.hu,
        )?;
        observe(&Iterate {
            iteration,
            traj: &traj,
            cost,
            residual,
        });
        if residual <= opts.tolerance {
            let solution = Solution {
                traj,
                costate: ws.lambda,
                cost,
                iterations: iteration,
                pmp_residual: residual,
            };
            let mut expansion = ws.exp;
            let sensitivity = if reuse {
                // A stationary point reached with another trajectory's curvature may be a
                // saddle that exact steps would not have stopped at: it stands only if the
                // exact backward pass finds every Q_uu positive definite there. At a solution
                // that pass is the auxiliary system's Riccati sweep, so the check also gives
                // the sensitivity. Its θ-blocks (the costates are final) are made beside the
                // exact expansion.
                let traj = &solution.traj;
                let (_, blocks) = beside(
                    || {
                        // This iteration expanded the solution to first order.
                        let order = ExpansionOrder::Hessians;
                        model.stage_expansions(
                            &problem.disc,
                            &traj.x,
                            &traj.u,
                            p,
                            order,
                            &mut expansion,
                        );
                    },
                    || param_blocks_along(problem, traj, &solution.costate, wrt),
                );
                let aux =
                    AuxiliarySystem::from_expansion(problem, &solution, &expansion, blocks, wrt);
                Some(aux.solve_requiring(Indefinite::Refuse { iteration })?)
            } else {
                None
            };
            return Ok(Expanded {
                solution,
                expansion,
                exact: exact || reuse,
                sensitivity,
            });
        }
        if iteration == opts.max_iterations {
            return Err(OcError::IterationLimit {
                iterations: iteration,
                residual,
                tolerance: opts.tolerance,
            });
        }
        // Raise the regularization until a backward pass and a line search both succeed. Far
        // from the optimum the exact Hamiltonian Hessian can be indefinite; there the
        // Gauss–Newton pass at the same regularization is tried before raising it.
        let modes: &[Hessian] = if (exact || reuse) && exact_mode {
            &[Hessian::Exact, Hessian::GaussNewton]
        } else {
            &[Hessian::GaussNewton]
        };
        'regularize: loop {
            if mu > opts.mu_max {
                return Err(OcError::LineSearch {
                    iteration,
                    residual,
                    mu,
                });
            }
            for &mode in modes {
                if !backward(problem, &traj, &fin.hx, &fin.hxx, mu, mode, &mut ws) {
                    continue;
                }
                if let Some(next_cost) = line_search(problem, &traj, cost, opts.min_step, &mut ws) {
                    std::mem::swap(&mut traj, &mut ws.cand);
                    cost = next_cost;
                    mu = (mu / 10.0).max(opts.mu_init);
                    break 'regularize;
                }
            }
            mu = (mu * 10.0).max(1e-8);
        }
        exact = exact || (exact_mode && !reuse && residual <= opts.exact_below);
    }
    unreachable!("the loop returns at max_iterations")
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

/// Cholesky factor of `a + μI` in the storage `buf` (moved in; given back by
/// [`Cholesky::unpack_dirty`]). `None` (with `buf` restored) when it is not positive definite.
fn factor<D: Dim>(
    a: &OMatrix<f64, D, D>,
    mu: f64,
    buf: &mut Option<OMatrix<f64, D, D>>,
) -> Option<Cholesky<f64, D>>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let mut storage = buf.take().expect("Cholesky storage is in place");
    storage.copy_from(a);
    for i in 0..storage.nrows() {
        storage[(i, i)] += mu;
    }
    let chol = Cholesky::new_unchecked(storage);
    let l = chol.l_dirty();
    let ok = (0..l.nrows()).all(|i| l[(i, i)].is_finite() && l[(i, i)] > 0.0);
    if ok {
        Some(chol)
    } else {
        *buf = Some(chol.unpack_dirty());
        None
    }
}

/// The backward pass into `ws.k`, `ws.big_k`, `ws.d1`, `ws.d2`; `false` when `Q_uu + μI` is not
/// positive definite somewhere. Allocates nothing.
///
/// The products of a backward step are tiny (n + m ≤ 17 for every model of the thesis), where
/// dynamic-size matrices cost more in loop set-up than in arithmetic; the common sizes get a
/// static-size instance (temporaries on the stack), every other size the workspace's
/// dynamic-size temporaries. Both are the same code.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    problem: &Problem,
    traj: &Trajectory,
    hx: &DVector<f64>,
    hxx: &DMatrix<f64>,
    mu: f64,
    hessian: Hessian,
    ws: &mut Workspace,
) -> bool {
    let (n, m) = (hx.len(), problem.model.info().m());
    let sweep = Sweep {
        problem,
        traj,
        hx,
        hxx,
        mu,
        hessian,
    };
    macro_rules! sized {
        ($(($n:literal, $m:literal)),*) => {
            match (n, m) {
                $(($n, $m) => sweep.run(
                    &mut RiccatiTemps::<Const<$n>, Const<$m>, Const<{ $n + $m }>>::new(n, m),
                    ws,
                ),)*
                _ => {
                    // Moved out (an empty stand-in allocates nothing) so that the sweep can
                    // borrow the rest of the workspace.
                    let mut temps = std::mem::replace(&mut ws.riccati, RiccatiTemps::new(0, 0));
                    let ok = sweep.run(&mut temps, ws);
                    ws.riccati = temps;
                    ok
                }
            }
        };
    }
    // Pendulum, cart-pole, two-link arm, three-link arm, rocket, quadrotor.
    sized!((2, 1), (4, 1), (4, 2), (6, 3), (13, 3), (13, 4))
}

/// The inputs of one backward pass.
struct Sweep<'a> {
    problem: &'a Problem<'a>,
    traj: &'a Trajectory,
    hx: &'a DVector<f64>,
    hxx: &'a DMatrix<f64>,
    mu: f64,
    hessian: Hessian,
}

impl Sweep<'_> {
    fn run<N: Dim, M: Dim, Z: Dim>(&self, r: &mut RiccatiTemps<N, M, Z>, ws: &mut Workspace) -> bool
    where
        DefaultAllocator: RiccatiAllocator<N, M, Z>,
    {
        let (n, m) = (r.vx.len(), r.qu.len());
        let (nd, md) = (N::from_usize(n), M::from_usize(m));
        // Dynamic-size data enters and leaves the sized temporaries as column-major slices.
        r.vx.as_mut_slice().copy_from_slice(self.hx.as_slice());
        r.vxx.as_mut_slice().copy_from_slice(self.hxx.as_slice());
        let (mut d1, mut d2) = (0.0, 0.0);
        for t in (0..self.problem.horizon).rev() {
            let e = &ws.exp[t];
            let lam = match self.hessian {
                Hessian::Exact => Some(&r.vx),
                Hessian::GaussNewton => None,
            };
            e.hamiltonian_hessian_into(lam, &mut r.qzz);
            let (fx, fu) = r.fz.as_mut_slice().split_at_mut(n * n);
            fx.copy_from_slice(e.fx.as_slice());
            fu.copy_from_slice(e.fu.as_slice());
            r.vxx_fz.gemm(1.0, &r.vxx, &r.fz, 0.0);
            r.qzz.gemm_tr(1.0, &r.fz, &r.vxx_fz, 1.0);
            let (cx, cu) = r.qz.as_mut_slice().split_at_mut(n);
            cx.copy_from_slice(e.cx.as_slice());
            cu.copy_from_slice(e.cu.as_slice());
            r.qz.gemv_tr(1.0, &r.fz, &r.vx, 1.0);
            r.qu.copy_from(&r.qz.rows_generic(n, md));
            r.qux.copy_from(&r.qzz.generic_view((n, 0), (md, nd)));
            r.quu.copy_from(&r.qzz.generic_view((n, n), (md, md)));
            match &self.problem.bounds {
                None => {
                    let Some(chol) = factor(&r.quu, self.mu, &mut r.chol) else {
                        return false;
                    };
                    r.k.copy_from(&r.qu);
                    chol.solve_mut(&mut r.k);
                    r.big_k.copy_from(&r.qux);
                    chol.solve_mut(&mut r.big_k);
                    r.chol = Some(chol.unpack_dirty());
                    r.k.neg_mut();
                    r.big_k.neg_mut();
                }
                Some(b) => {
                    let (kt, kk) = (&mut ws.k[t], &mut ws.big_k[t]);
                    let u = &self.traj.u[t];
                    let gains = ws
                        .box_qp
                        .gains(&r.quu, self.mu, &r.qu, &r.qux, u, b, kt, kk);
                    if gains.is_none() {
                        return false;
                    }
                    r.k.as_mut_slice().copy_from_slice(kt.as_slice());
                    r.big_k.as_mut_slice().copy_from_slice(kk.as_slice());
                }
            }
            if r.k.iter().chain(r.big_k.iter()).any(|v| !v.is_finite()) {
                return false;
            }
            ws.k[t].as_mut_slice().copy_from_slice(r.k.as_slice());
            ws.big_k[t]
                .as_mut_slice()
                .copy_from_slice(r.big_k.as_slice());
            let (kt, kk) = (&r.k, &r.big_k);
            d1 += kt.dot(&r.qu);
            r.quu_kt.gemv(1.0, &r.quu, kt, 0.0);
            d2 += 0.5 * kt.dot(&r.quu_kt);
            // V_x = q_x + Kᵀ(Q_uu k + q_u) + Q_uxᵀ k;
            // V_xx = sym(Q_xx + Kᵀ(Q_uu K + Q_ux) + Q_uxᵀ K).
            r.quu_kt += &r.qu;
            r.vx.copy_from(&r.qz.rows_generic(0, nd));
            r.vx.gemv_tr(1.0, kk, &r.quu_kt, 1.0);
            r.vx.gemv_tr(1.0, &r.qux, kt, 1.0);
            r.quu_k.copy_from(&r.qux);
            r.quu_k.gemm(1.0, &r.quu, kk, 1.0);
            r.vxx.copy_from(&r.qzz.generic_view((0, 0), (nd, nd)));
            r.vxx.gemm_tr(1.0, kk, &r.quu_k, 1.0);
            r.vxx.gemm_tr(1.0, &r.qux, kk, 1.0);
            for i in 0..n {
                for j in 0..i {
                    let s = 0.5 * (r.vxx[(i, j)] + r.vxx[(j, i)]);
                    r.vxx[(i, j)] = s;
                    r.vxx[(j, i)] = s;
                }
            }
        }
        ws.d1 = d1;
        ws.d2 = d2;
        true
    }
}

/// The box-constrained QP of a bounded backward step (m controls) and its workspace,
/// allocated once per solve: no iteration of the projected Newton method allocates.
pub(crate) struct BoxQp {
    /// `Q_uu + μI`.
    h: DMatrix<f64>,
    lo: DVector<f64>,
    hi: DVector<f64>,
    grad: DVector<f64>,
    step: DVector<f64>,
    cand: DVector<f64>,
    hk: DVector<f64>,
    /// `q_u`, `Q_ux`.
    qu: DVector<f64>,
    qux: DMatrix<f64>,
    /// Which components are free (not held at a bound by the gradient).
    free: Vec<bool>,
    /// Storage of the Cholesky factor of `h` with its clamped rows and columns replaced by
    /// the identity (so one m×m solve gives the free block's solution and zeros elsewhere).
    masked: Option<DMatrix<f64>>,
}

impl BoxQp {
    /// The workspace for m controls and n states.
    pub(crate) fn new(n: usize, m: usize) -> Self {
        Self {
            h: DMatrix::zeros(m, m),
            lo: DVector::zeros(m),
            hi: DVector::zeros(m),
            grad: DVector::zeros(m),
            step: DVector::zeros(m),
            cand: DVector::zeros(m),
            hk: DVector::zeros(m),
            qu: DVector::zeros(m),
            qux: DMatrix::zeros(m, n),
            free: vec![true; m],
            masked: Some(DMatrix::zeros(m, m)),
        }
    }

    /// Gains of the bounded backward step at controls `u`: `k` minimizes
    /// `½kᵀ(Q_uu + μI)k + q_uᵀk` subject to `lower − u ≤ k ≤ upper − u` (projected Newton,
    /// Tassa et al. 2014, from `k = 0`); `K` is zero on the clamped rows and
    /// `−H_ff⁻¹ Q_ux,f` on the free ones. `None` when the free block is not positive definite.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn gains<M: Dim, N: Dim, S1, S2, S3>(
        &mut self,
        quu: &Matrix<f64, M, M, S1>,
        mu: f64,
        qu: &Matrix<f64, M, U1, S2>,
        qux: &Matrix<f64, M, N, S3>,
        u: &DVector<f64>,
        bounds: &ControlBounds,
        k: &mut DVector<f64>,
        kk: &mut DMatrix<f64>,
    ) -> Option<()>
    where
        S1: RawStorage<f64, M, M> + IsContiguous,
        S2: RawStorage<f64, M> + IsContiguous,
        S3: RawStorage<f64, M, N> + IsContiguous,
    {
        self.h.as_mut_slice().copy_from_slice(quu.as_slice());
        self.qu.as_mut_slice().copy_from_slice(qu.as_slice());
        self.qux.as_mut_slice().copy_from_slice(qux.as_slice());
        for i in 0..self.h.nrows() {
            self.h[(i, i)] += mu;
        }
        self.lo.copy_from(&bounds.lower);
        self.lo -= u;
        self.hi.copy_from(&bounds.upper);
        self.hi -= u;
        k.fill(0.0);
        clamp(k, &self.lo, &self.hi);
        for _ in 0..100 {
            self.gradient_and_free_set(k);
            if !self.free.contains(&true) {
                break;
            }
            let chol = self.factor_masked()?;
            self.step.copy_from(&self.grad);
            for (s, &free) in self.step.iter_mut().zip(&self.free) {
                if !free {
                    *s = 0.0;
                }
            }
            chol.solve_mut(&mut self.step);
            self.masked = Some(chol.unpack_dirty());
            self.step.neg_mut();
            let tiny = 1e-15 * (1.0 + k.amax());
            if self.step.amax() <= tiny {
                break;
            }
            let v0 = quadratic(&self.h, &self.qu, k, &mut self.hk);
            let gk = self.grad.dot(k);
            let mut alpha = 1.0;
            let accepted = loop {
                self.cand.copy_from(k);
                self.cand.axpy(alpha, &self.step, 1.0);
                clamp(&mut self.cand, &self.lo, &self.hi);
                let decrease = 0.1 * (self.grad.dot(&self.cand) - gk);
                if quadratic(&self.h, &self.qu, &self.cand, &mut self.hk) <= v0 + decrease {
                    break true;
                }
                alpha *= 0.5;
                if alpha < 1e-12 {
                    break false;
                }
            };
            let moved = (0..k.len()).any(|i| (self.cand[i] - k[i]).abs() > tiny);
            if !(accepted && moved) {
                break;
            }
            k.copy_from(&self.cand);
        }
        self.gradient_and_free_set(k);
        kk.fill(0.0);
        if self.free.contains(&true) {
            let chol = self.factor_masked()?;
            kk.copy_from(&self.qux);
            for (row, &free) in self.free.iter().enumerate() {
                if !free {
                    kk.row_mut(row).fill(0.0);
                }
            }
            chol.solve_mut(kk);
            self.masked = Some(chol.unpack_dirty());
            kk.neg_mut();
        }
        Some(())
    }

    /// `grad = q_u + Hk` and the free set: a component is clamped when it sits at a bound and
    /// the gradient pushes it outwards.
    fn gradient_and_free_set(&mut self, k: &DVector<f64>) {
        self.grad.copy_from(&self.qu);
        self.grad.gemv(1.0, &self.h, k, 1.0);
        for i in 0..k.len() {
            let (v, d) = (k[i], self.grad[i]);
            self.free[i] = !((v <= self.lo[i] && d > 0.0) || (v >= self.hi[i] && d < 0.0));
        }
    }

    /// Cholesky factor of the masked `h` in the workspace's storage; `None` (storage kept)
    /// when the free block is not positive definite.
    fn factor_masked(&mut self) -> Option<Cholesky<f64, Dyn>> {
        let mut storage = self.masked.take().expect("Cholesky storage is in place");
        for j in 0..storage.ncols() {
            for i in 0..storage.nrows() {
                storage[(i, j)] = match (self.free[i] && self.free[j], i == j) {
                    (true, _) => self.h[(i, j)],
                    (false, true) => 1.0,
                    (false, false) => 0.0,
                };
            }
        }
        let chol = Cholesky::new_unchecked(storage);
        let l = chol.l_dirty();
        if (0..l.nrows()).all(|i| l[(i, i)].is_finite() && l[(i, i)] > 0.0) {
            Some(chol)
        } else {
            self.masked = Some(chol.unpack_dirty());
            None
        }
    }
}

fn clamp(k: &mut DVector<f64>, lo: &DVector<f64>, hi: &DVector<f64>) {
    for i in 0..k.len() {
        k[i] = k[i].clamp(lo[i], hi[i]);
    }
}

/// `½kᵀHk + gᵀk`, with `hk` as scratch.
fn quadratic(h: &DMatrix<f64>, g: &DVector<f64>, k: &DVector<f64>, hk: &mut DVector<f64>) -> f64 {
    hk.gemv(1.0, h, k, 0.0);
    0.5 * k.dot(hk) + g.dot(k)
}

/// Backtracking on the step length α into `ws.cand`; accepts when the actual decrease is at
/// least a small fraction of the predicted one. When the prediction is at rounding level the
/// cost says nothing: a step that does not raise it is taken and the PMP residual of the next
/// iterate decides convergence. Returns the candidate's cost, `None` when no step length worked
/// at this regularization.
pub(crate) fn line_search(
    problem: &Problem,
    traj: &Trajectory,
    cost: f64,
    min_step: f64,
    ws: &mut Workspace,
) -> Option<f64> {
    let model = problem.model;
    let p = &problem.params;
    let rounding = 1e-13 * (1.0 + cost.abs());
    let cand = &mut ws.cand;
    let mut alpha = 1.0;
    while alpha >= min_step {
        cand.x[0].copy_from(&problem.x0);
        let mut ok = true;
        for t in 0..problem.horizon {
            ws.dx.copy_from(&cand.x[t]);
            ws.dx -= &traj.x[t];
            let ut = &mut cand.u[t];
            ut.copy_from(&traj.u[t]);
            ut.axpy(alpha, &ws.k[t], 1.0);
            ut.gemv(1.0, &ws.big_k[t], &ws.dx, 1.0);
            if let Some(b) = &problem.bounds {
                for i in 0..ut.len() {
                    ut[i] = ut[i].clamp(b.lower[i], b.upper[i]);
                }
            }
            let (done, next) = cand.x.split_at_mut(t + 1);
            let next = &mut next[0];
            model.step_into(
                &problem.disc,
                problem.disc.stage(t),
                done[t].as_slice(),
                cand.u[t].as_slice(),
                p,
                next.as_mut_slice(),
                &mut ws.scratch,
            );
            if next.iter().any(|v| !v.is_finite()) {
                ok = false;
                break;
            }
        }
        if ok {
            let new_cost = problem.cost(cand);
            let expected = -(alpha * ws.d1 + alpha * alpha * ws.d2);
            if new_cost.is_finite() {
                if expected > rounding {
                    if cost - new_cost >= 1e-4 * expected {
                        return Some(new_cost);
                    }
                } else if new_cost <= cost + rounding {
                    return Some(new_cost);
                }
            }
        }
        alpha *= 0.5;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::BoxQp;
    use crate::alloc_tests::{model, problem};
    use crate::aux::{AuxiliarySystem, Indefinite};
    use crate::problem::ControlBounds;
    use crate::OcError;
    use nalgebra::{DMatrix, DVector};

    /// The Riccati sweep that checks a near solve's solution gives the plain sweep's
    /// sensitivity at a minimum, and refuses a stage whose `Q_uu` is indefinite, where the plain
    /// one solves by LU.
    #[test]
    fn the_minimum_check_refuses_an_indefinite_q_uu() {
        let model = model();
        let problem = problem(&model, 20);
        let sol = super::solve(&problem, None, &super::DdpOptions::default()).unwrap();
        let mut aux = AuxiliarySystem::along(&problem, &sol, &[0, 1, 2]).unwrap();
        let check = Indefinite::Refuse { iteration: 3 };
        let (plain, checked) = (aux.solve().unwrap(), aux.solve_requiring(check).unwrap());
        assert_eq!((&plain.dx, &plain.du), (&checked.dx, &checked.du));
        aux.stages[7].huu[(0, 0)] = -1e3;
        assert!(aux.solve().is_ok());
        match aux.solve_requiring(check) {
            Err(OcError::NotAMinimum { iteration: 3 }) => {}
            other => panic!("{other:?}"),
        }
    }

    /// The box QP's answer satisfies the QP's optimality conditions (convex, so they are
    /// sufficient): zero gradient on free components, a gradient pushing outwards on clamped
    /// ones; and the feedback rows solve `H_ff K_f = −Q_ux,f`, zero on clamped rows.
    #[test]
    fn box_qp_meets_its_optimality_conditions() {
        let mut seed = 7u64;
        let mut uniform = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let m = 4;
        let mut clamped_seen = 0;
        for _ in 0..200 {
            let a = DMatrix::from_fn(m, m, |_, _| uniform());
            let quu = &a * a.transpose() + DMatrix::identity(m, m) * 0.1;
            let qu = DVector::from_fn(m, |_, _| 3.0 * uniform());
            let qux = DMatrix::from_fn(m, 3, |_, _| uniform());
            let u = DVector::from_fn(m, |_, _| 0.5 * uniform());
            let bounds = ControlBounds {
                lower: DVector::from_element(m, -1.0),
                upper: DVector::from_element(m, 1.0),
            };
            let mut qp = BoxQp::new(3, m);
            let (mut k, mut kk) = (DVector::zeros(m), DMatrix::zeros(m, 3));
            qp.gains(&quu, 0.0, &qu, &qux, &u, &bounds, &mut k, &mut kk)
                .unwrap();
            let grad = &qu + &quu * &k;
            let free: Vec<bool> = (0..m)
                .map(|i| {
                    let (lo, hi) = (-1.0 - u[i], 1.0 - u[i]);
                    assert!(k[i] >= lo - 1e-12 && k[i] <= hi + 1e-12, "k out of the box");
                    if k[i] <= lo + 1e-12 {
                        assert!(grad[i] >= -1e-9, "at the lower bound, gradient {}", grad[i]);
                        false
                    } else if k[i] >= hi - 1e-12 {
                        assert!(grad[i] <= 1e-9, "at the upper bound, gradient {}", grad[i]);
                        false
                    } else {
                        assert!(grad[i].abs() <= 1e-9, "free, gradient {}", grad[i]);
                        true
                    }
                })
                .collect();
            clamped_seen += free.iter().filter(|f| !**f).count();
            for i in 0..m {
                for c in 0..3 {
                    if free[i] {
                        let row: f64 = (0..m)
                            .filter(|&j| free[j])
                            .map(|j| quu[(i, j)] * kk[(j, c)])
                            .sum();
                        assert!((row + qux[(i, c)]).abs() <= 1e-9, "feedback row {i}");
                    } else {
                        assert_eq!(kk[(i, c)], 0.0, "clamped row {i} has feedback");
                    }
                }
            }
        }
        assert!(clamped_seen > 50, "the cases must exercise the bounds");
    }
}
