//! Exact derivatives of a generic [`Model`] through num-dual, behind the object-safe
//! [`DynModel`] interface that solvers and plugins use.
//!
//! * [`StageExpansion`]: `F, G`, the cost gradient, the cost Hessian and the Hessian of every
//!   component of `f` over `z = (x, u)`. The Hamiltonian Hessian `H_zz = c_zz + Σ λ_i ∂²f_i` is
//!   then a contraction for any costate — DDP, iLQR and the costates all use one expansion per
//!   iterate.
//! * [`ParamBlocks`]: the θ-blocks `E = ∂f/∂θ`, `H_xθ`, `H_uθ`; only the mixed block
//!   `∂²H/∂z∂θ` is formed, never `∂²H/∂θ²`.
//!
//! Every derivative comes from passes of num-dual's *scalar* dual numbers: a [`Dual64`] pass
//! per direction for first derivatives, a [`HyperDual64`] pass per pair of directions for
//! second ones — only the pairs that one evaluation with a [`Pattern`] finds possibly nonzero
//! at that point (48 of the quadrotor's 153), and through the step only where the step's
//! pattern has them. num-dual's vector duals carry all directions at once but move `(n+m)²`
//! numbers through every operation (a 17-direction second-order dual is 2.4 kB): memory copies
//! were half of the quadrotor's expansion. The smallest models (`n + m ≤ 6` known at compile
//! time, [`Model::DIRECTIONS`]: pendulum, cart-pole) have their second derivatives from one
//! pass of vector duals of exactly their size, cheaper there than the scalar passes. Each model
//! is compiled for `f64`, `Dual64` and either its vector duals or `HyperDual64` and the two
//! pattern types, never both.

use crate::discretize::{step, step_into, Discretization};
use crate::model::{Model, ModelInfo, Scalar, Stage};

use crate::pattern::{Dependence, Pattern, MAX_DIRECTIONS};
use nalgebra::{
    DMatrix, DVector, DVectorView, DVectorViewMut, Dim, IsContiguous, Matrix, RawStorage,
    RawStorageMut, U1,
};
use num_dual::{Dual64, HyperDual64};

/// Derivatives of one stage `t` at `(x_t, u_t)` with costate `λ_{t+1}`.
#[derive(Clone, Debug)]
pub struct StageDerivs {
    /// Next state `f(x, u, θ)`.
    pub f: DVector<f64>,
    /// Stage cost value.
    pub cost: f64,
    /// `∂f/∂x` (n×n).
    pub fx: DMatrix<f64>,
    /// `∂f/∂u` (n×m).
    pub fu: DMatrix<f64>,
    /// `∂f/∂θ_w` (n×r_w).
    pub fp: DMatrix<f64>,
    /// `∂c/∂x` (n).
    pub cx: DVector<f64>,
    /// `∂c/∂u` (m).
    pub cu: DVector<f64>,
    /// `∂²H/∂x²` (n×n).
    pub hxx: DMatrix<f64>,
    /// `∂²H/∂x∂u` (n×m).
    pub hxu: DMatrix<f64>,
    /// `∂²H/∂u²` (m×m).
    pub huu: DMatrix<f64>,
    /// `∂²H/∂x∂θ_w` (n×r_w).
    pub hxp: DMatrix<f64>,
    /// `∂²H/∂u∂θ_w` (m×r_w).
    pub hup: DMatrix<f64>,
}

/// Derivatives of the final cost at `x_T`.
#[derive(Clone, Debug)]
pub struct FinalDerivs {
    /// `h(x_T)`.
    pub cost: f64,
    /// `∂h/∂x` (n).
    pub hx: DVector<f64>,
    /// `∂²h/∂x²` (n×n).
    pub hxx: DMatrix<f64>,
    /// `∂²h/∂x∂θ_w` (n×r_w).
    pub hxp: DMatrix<f64>,
}

/// First-order derivatives of one stage: step Jacobians and the stage-cost gradient.
#[derive(Clone, Debug)]
pub struct StageJacobian {
    /// Next state.
    pub f: DVector<f64>,
    /// Stage cost value.
    pub cost: f64,
    /// `∂c/∂x` (n).
    pub cx: DVector<f64>,
    /// `∂c/∂u` (m).
    pub cu: DVector<f64>,
    /// `∂f/∂x` (n×n).
    pub fx: DMatrix<f64>,
    /// `∂f/∂u` (n×m).
    pub fu: DMatrix<f64>,
    /// `∂f/∂θ_w` (n×r_w).
    pub fp: DMatrix<f64>,
}

/// Second-order expansion of one stage in `z = (x, u)`, independent of the costate.
///
/// Holds everything a DDP/iLQR backward pass and the costate recursion need; the Hamiltonian
/// Hessian for a costate `λ⁺` is [`StageExpansion::hamiltonian_hessian_into`].
#[derive(Clone, Debug)]
pub struct StageExpansion {
    /// Next state `f(x, u, θ)`.
    pub f: DVector<f64>,
    /// Stage cost value.
    pub cost: f64,
    /// `∂f/∂x` (n×n).
    pub fx: DMatrix<f64>,
    /// `∂f/∂u` (n×m).
    pub fu: DMatrix<f64>,
    /// `∂c/∂x` (n).
    pub cx: DVector<f64>,
    /// `∂c/∂u` (m).
    pub cu: DVector<f64>,
    /// `∂²c/∂z²`, the (n+m)×(n+m) matrix stored column-major (length (n+m)²).
    pub czz: DVector<f64>,
    /// Column i: `∂²f_i/∂z²`, stored like `czz` ((n+m)² × n).
    pub fzz: DMatrix<f64>,
}

impl StageExpansion {
    /// A zero expansion for n states and m controls (the per-solve workspace entry).
    pub fn zeros(n: usize, m: usize) -> Self {
        let nm = n + m;
        Self {
            f: DVector::zeros(n),
            cost: 0.0,
            fx: DMatrix::zeros(n, n),
            fu: DMatrix::zeros(n, m),
            cx: DVector::zeros(n),
            cu: DVector::zeros(m),
            czz: DVector::zeros(nm * nm),
            fzz: DMatrix::zeros(nm * nm, n),
        }
    }

    /// Writes `H_zz = c_zz + Σ_i λ_i ∂²f_i/∂z²` into `out` ((n+m)×(n+m)); with `lam = None`
    /// only the cost Hessian (the Gauss–Newton approximation). Does not allocate.
    pub fn hamiltonian_hessian_into<Z: Dim, S, N: Dim, SL>(
        &self,
        lam: Option<&Matrix<f64, N, U1, SL>>,
        out: &mut Matrix<f64, Z, Z, S>,
    ) where
        S: RawStorageMut<f64, Z, Z> + IsContiguous,
        SL: RawStorage<f64, N> + IsContiguous,
    {
        let len = self.czz.len();
        assert_eq!(out.len(), len, "H_zz has the wrong size");
        let mut flat = DVectorViewMut::from_slice(out.as_mut_slice(), len);
        flat.copy_from(&self.czz);
        if let Some(lam) = lam {
            let lam = DVectorView::from_slice(lam.as_slice(), lam.len());
            flat.gemv(1.0, &self.fzz, &lam, 1.0);
        }
    }
}

/// How much of a [`StageExpansion`] [`DynModel::stage_expansions`] computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExpansionOrder {
    /// The values, the step Jacobians and the cost gradient only (`n + m` first-order passes);
    /// `czz` and `fzz` are left as they were — a solver that keeps the second-order terms of a
    /// nearby trajectory.
    First,
    /// The first-order terms and the cost Hessian `czz` (Gauss–Newton); `fzz` is left as it was.
    GaussNewton,
    /// Everything, the dynamics Hessians `fzz` included.
    Exact,
    /// What [`ExpansionOrder::Exact`] adds to an expansion whose first-order terms are already
    /// at these points (one to [`ExpansionOrder::First`] or [`ExpansionOrder::GaussNewton`]
    /// there): the same result, without the first-order passes where the second-order ones do
    /// not give them anyway.
    Hessians,
}

impl ExpansionOrder {
    /// Whether the order computes the dynamics Hessians `fzz`.
    pub fn has_dynamics_hessians(self) -> bool {
        matches!(self, Self::Exact | Self::Hessians)
    }
}

/// The θ-blocks of one stage for the parameters asked for (θ_w).
#[derive(Clone, Debug)]
pub struct ParamBlocks {
    /// `∂f/∂θ_w` (n×r_w).
    pub fp: DMatrix<f64>,
    /// `∂²H/∂x∂θ_w` (n×r_w).
    pub hxp: DMatrix<f64>,
    /// `∂²H/∂u∂θ_w` (m×r_w).
    pub hup: DMatrix<f64>,
}

impl ParamBlocks {
    /// Zero blocks for n states, m controls and r parameter columns.
    pub fn zeros(n: usize, m: usize, r: usize) -> Self {
        Self {
            fp: DMatrix::zeros(n, r),
            hxp: DMatrix::zeros(n, r),
            hup: DMatrix::zeros(m, r),
        }
    }
}

/// Object-safe face of a [`Model`]; implemented for every model, so solvers take
/// `&dyn DynModel` and never know which system they drive.
///
/// `wrt` lists the parameter indices to differentiate with respect to (θ_w); the returned
/// θ-blocks have one column per entry, in that order. The batched methods
/// ([`DynModel::stage_expansions`], [`DynModel::param_blocks`], [`DynModel::step_into`]) have
/// correct but slower defaults, so a hand-written `DynModel` needs only the per-stage ones.
pub trait DynModel: Send + Sync {
    /// Variable names and dimensions.
    fn info(&self) -> &ModelInfo;
    /// Continuous-time dynamics `ẋ = f_c(s, x, u, θ)` at stage `s`.
    fn dynamics(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64>;
    /// Discrete step `x⁺ = f(s, x, u, θ)` of stage `s` (made by [`Discretization::stage`]).
    fn step(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
    ) -> DVector<f64>;
    /// [`DynModel::step`] into `out` (length n); `scratch` holds at least `4n` values (used by
    /// RK4). Allocation-free for every [`Model`]; the default (for hand-written `DynModel`s)
    /// calls [`DynModel::step`].
    #[allow(clippy::too_many_arguments)]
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
        let _ = scratch;
        out.copy_from_slice(self.step(disc, s, x, u, p).as_slice());
    }
    /// Stage cost `c(s, x, u, θ)`.
    fn stage_cost(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> f64;
    /// Final cost `h(x, θ)`.
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64;
    /// Step Jacobians, cost gradient and Hamiltonian Hessian blocks of stage `s`.
    #[allow(clippy::too_many_arguments)]
    fn stage_derivs(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        lam_next: &[f64],
        wrt: &[usize],
    ) -> StageDerivs;
    /// Final-cost gradient and Hessian blocks.
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs;
    /// Step Jacobians and cost gradient of stage `s` only (first-order duals: cheaper).
    #[allow(clippy::too_many_arguments)]
    fn stage_jacobian(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        wrt: &[usize],
    ) -> StageJacobian;
    /// Expansions of stages `t = 0..out.len()` (at [`Discretization::stage`]`(t)`) at
    /// `(x[t], u[t])` to the given [`ExpansionOrder`], written into `out` (entries made by
    /// [`StageExpansion::zeros`]); no θ directions. The lower orders leave the second-order
    /// fields they do not compute as they were, and cost far less: `n + m` dual passes for
    /// [`ExpansionOrder::First`] against `(n+m)(n+m+1)/2` hyper-dual ones for [`ExpansionOrder::Exact`].
    fn stage_expansions(
        &self,
        disc: &Discretization,
        x: &[DVector<f64>],
        u: &[DVector<f64>],
        p: &[f64],
        order: ExpansionOrder,
        out: &mut [StageExpansion],
    ) {
        // Default for hand-written `DynModel`s: from `stage_derivs`, using that the Hamiltonian
        // Hessian is affine in λ (∂²f_i = H_zz(e_i) − H_zz(0)). Costs n + 1 calls per stage;
        // every `Model` gets the one-pass version.
        for (t, e) in out.iter_mut().enumerate() {
            let (n, m) = (e.fx.nrows(), e.fu.ncols());
            let (xt, ut) = (x[t].as_slice(), u[t].as_slice());
            let hessian = |d: &StageDerivs| {
                let mut h = DMatrix::zeros(n + m, n + m);
                h.view_mut((0, 0), (n, n)).copy_from(&d.hxx);
                h.view_mut((0, n), (n, m)).copy_from(&d.hxu);
                h.view_mut((n, 0), (m, n)).tr_copy_from(&d.hxu);
                h.view_mut((n, n), (m, m)).copy_from(&d.huu);
                h
            };
            let mut lam = vec![0.0; n];
            let s = disc.stage(t);
            if order == ExpansionOrder::First {
                let d = self.stage_jacobian(disc, s, xt, ut, p, &[]);
                (e.f, e.cost, e.fx, e.fu, e.cx, e.cu) = (d.f, d.cost, d.fx, d.fu, d.cx, d.cu);
                continue;
            }
            let d0 = self.stage_derivs(disc, s, xt, ut, p, &lam, &[]);
            let h0 = hessian(&d0);
            e.czz.copy_from_slice(h0.as_slice());
            if order.has_dynamics_hessians() {
                let len = (n + m) * (n + m);
                for i in 0..n {
                    lam[i] = 1.0;
                    let hi = hessian(&self.stage_derivs(disc, s, xt, ut, p, &lam, &[])) - &h0;
                    lam[i] = 0.0;
                    e.fzz.as_mut_slice()[i * len..(i + 1) * len].copy_from_slice(hi.as_slice());
                }
            }
            e.f.copy_from(&d0.f);
            e.cost = d0.cost;
            e.fx.copy_from(&d0.fx);
            e.fu.copy_from(&d0.fu);
            e.cx.copy_from(&d0.cx);
            e.cu.copy_from(&d0.cu);
        }
    }
    /// θ-blocks of stages `t = 0..out.len()` at `(x[t], u[t])` with costates `lam_next[t]`
    /// (= λ_{t+1}), written into `out` (entries made by [`ParamBlocks::zeros`] with
    /// `wrt.len()` columns).
    #[allow(clippy::too_many_arguments)]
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
        // Default for hand-written `DynModel`s: one `stage_derivs` call per stage.
        for (t, b) in out.iter_mut().enumerate() {
            let (xt, ut, lt) = (x[t].as_slice(), u[t].as_slice(), lam_next[t].as_slice());
            let d = self.stage_derivs(disc, disc.stage(t), xt, ut, p, lt, wrt);
            b.fp.copy_from(&d.fp);
            b.hxp.copy_from(&d.hxp);
            b.hup.copy_from(&d.hup);
        }
    }
}

impl<M: Model> DynModel for M {
    fn info(&self) -> &ModelInfo {
        Model::info(self)
    }
    fn dynamics(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64> {
        let mut dx = vec![0.0; x.len()];
        Model::dynamics(self, s, x, u, p, &mut dx);
        DVector::from_vec(dx)
    }
    fn step(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
    ) -> DVector<f64> {
        DVector::from_vec(step(self, disc, s, x, u, p))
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
        step_into(self, disc, s, x, u, p, out, scratch)
    }
    fn stage_cost(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> f64 {
        Model::stage_cost(self, s, x, u, p)
    }
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64 {
        Model::final_cost(self, x, p)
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
        let (n, m, r) = (x.len(), u.len(), wrt.len());
        let xs = [DVector::from_column_slice(x)];
        let us = [DVector::from_column_slice(u)];
        let lam = [DVector::from_column_slice(lam_next)];
        let mut e = [StageExpansion::zeros(n, m)];
        expand(self, disc, s, &xs, &us, p, ExpansionOrder::Exact, &mut e);
        let [e] = e;
        let mut pb = [ParamBlocks::zeros(n, m, r)];
        param_stages(self, disc, s, &xs, &us, p, &lam, wrt, &mut pb);
        let [pb] = pb;
        let mut h = DMatrix::zeros(n + m, n + m);
        e.hamiltonian_hessian_into(Some(&lam[0]), &mut h);
        StageDerivs {
            f: e.f,
            cost: e.cost,
            fx: e.fx,
            fu: e.fu,
            fp: pb.fp,
            cx: e.cx,
            cu: e.cu,
            hxx: h.view((0, 0), (n, n)).into_owned(),
            hxu: h.view((0, n), (n, m)).into_owned(),
            huu: h.view((n, n), (m, m)).into_owned(),
            hxp: pb.hxp,
            hup: pb.hup,
        }
    }
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs {
        let n = x.len();
        let mut xd: Vec<HyperDual64> = x.iter().map(|&v| HyperDual64::from_re(v)).collect();
        let mut pd: Vec<HyperDual64> = p.iter().map(|&v| HyperDual64::from_re(v)).collect();
        let mut out = FinalDerivs {
            cost: Model::final_cost(self, x, p),
            hx: DVector::zeros(n),
            hxx: DMatrix::zeros(n, n),
            hxp: DMatrix::zeros(n, wrt.len()),
        };
        // Which pairs (and gradients) may be nonzero: one pattern evaluation, when the pairs
        // are many: a final cost on a few of the states has few.
        let pattern =
            (n * (n + 1) / 2 >= TRACED_PAIRS && n + wrt.len() <= MAX_DIRECTIONS).then(|| {
                let xs: Vec<Pattern> = (0..n).map(|a| Pattern::direction(x[a], a)).collect();
                let mut ps: Vec<Pattern> = p.iter().map(|&v| Pattern::constant(v)).collect();
                for (j, &k) in wrt.iter().enumerate() {
                    ps[k] = Pattern::direction(p[k], n + j);
                }
                Model::final_cost(self, &xs, &ps)
            });
        let has = |a: usize, b: usize| {
            pattern
                .as_ref()
                .is_none_or(|h| h.pair(a, b) || a == b && h.dep >> a & 1 == 1)
        };
        for a in 0..n {
            xd[a].eps1 = 1.0;
            for b in a..n {
                if !has(a, b) {
                    continue;
                }
                xd[b].eps2 = 1.0;
                let h = self.final_cost(&xd, &pd);
                if b == a {
                    out.hx[a] = h.eps1;
                }
                out.hxx[(a, b)] = h.eps1eps2;
                out.hxx[(b, a)] = h.eps1eps2;
                xd[b].eps2 = 0.0;
            }
            xd[a].eps1 = 0.0;
        }
        for (j, &k) in wrt.iter().enumerate() {
            pd[k].eps2 = 1.0;
            for a in (0..n).filter(|&a| has(a, n + j)) {
                xd[a].eps1 = 1.0;
                out.hxp[(a, j)] = self.final_cost(&xd, &pd).eps1eps2;
                xd[a].eps1 = 0.0;
            }
            pd[k].eps2 = 0.0;
        }
        out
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
        let (n, m) = (x.len(), u.len());
        let mut w = Pass::<Dual64>::new(n, m, p);
        w.at(x, u);
        let mut out = StageJacobian {
            f: DVector::zeros(n),
            cost: Model::stage_cost(self, s, x, u, p),
            cx: DVector::zeros(n),
            cu: DVector::zeros(m),
            fx: DMatrix::zeros(n, n),
            fu: DMatrix::zeros(n, m),
            fp: DMatrix::zeros(n, wrt.len()),
        };
        for a in 0..n + m {
            w.z()[a].eps = 1.0;
            w.step(self, disc, s);
            let c = w.cost(self, s);
            for (i, fi) in w.f().iter().enumerate() {
                set_jacobian(&mut out.fx, &mut out.fu, i, a, fi.eps);
            }
            set_gradient(&mut out.cx, &mut out.cu, a, c.eps);
            w.z()[a].eps = 0.0;
        }
        out.f = DVector::from_iterator(n, w.f().iter().map(|fi| fi.re));
        for (j, &k) in wrt.iter().enumerate() {
            w.p()[k].eps = 1.0;
            w.step(self, disc, s);
            for (i, fi) in w.f().iter().enumerate() {
                out.fp[(i, j)] = fi.eps;
            }
            w.p()[k].eps = 0.0;
        }
        out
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
        expand(self, disc, disc.stage(0), x, u, p, order, out)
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
        param_stages(self, disc, disc.stage(0), x, u, p, lam_next, wrt, out)
    }
}

/// One evaluation point of a model in dual numbers `D` — `z = (x, u)`, θ, and the buffers of
/// its step, in one allocation — whose directions the derivative passes seed and clear one at
/// a time.
struct Pass<D> {
    n: usize,
    /// `n + m`, then `n + m + r`: where `z` and θ end in `buf`.
    z_end: usize,
    p_end: usize,
    /// `[z | θ | x⁺ | the integrator's scratch (4n)]`.
    buf: Vec<D>,
}

impl<D: Scalar> Pass<D> {
    /// A point for `n` states and `m` controls at parameters `p`, nothing seeded.
    fn new(n: usize, m: usize, p: &[f64]) -> Self {
        let (z_end, p_end) = (n + m, n + m + p.len());
        let mut buf = vec![D::from(0.0); p_end + 5 * n];
        for (b, &v) in buf[z_end..p_end].iter_mut().zip(p) {
            *b = D::from(v);
        }
        Self {
            n,
            z_end,
            p_end,
            buf,
        }
    }
    /// Moves the point to `(x, u)`, clearing every seed of `z`.
    fn at(&mut self, x: &[f64], u: &[f64]) {
        for (zi, &v) in self.z().iter_mut().zip(x.iter().chain(u)) {
            *zi = D::from(v);
        }
    }
    /// `z = (x, u)`, to seed.
    fn z(&mut self) -> &mut [D] {
        &mut self.buf[..self.z_end]
    }
    /// θ, to seed.
    fn p(&mut self) -> &mut [D] {
        &mut self.buf[self.z_end..self.p_end]
    }
    /// The last step's `x⁺`.
    fn f(&self) -> &[D] {
        &self.buf[self.p_end..self.p_end + self.n]
    }
    /// The step of stage `s` from the point, into [`Pass::f`].
    fn step<M: Model>(&mut self, model: &M, disc: &Discretization, s: Stage) {
        let (inputs, outputs) = self.buf.split_at_mut(self.p_end);
        let (z, p) = inputs.split_at(self.z_end);
        let (x, u) = z.split_at(self.n);
        let (f, scratch) = outputs.split_at_mut(self.n);
        step_into(model, disc, s, x, u, p, f, scratch);
    }
    /// The stage cost of stage `s` at the point.
    fn cost<M: Model>(&self, model: &M, s: Stage) -> D {
        let (z, p) = self.buf[..self.p_end].split_at(self.z_end);
        let (x, u) = z.split_at(self.n);
        model.stage_cost(s, x, u, p)
    }
}

/// Writes `∂f_i/∂z_a` into `fx` (a < n) or `fu`.
fn set_jacobian(fx: &mut DMatrix<f64>, fu: &mut DMatrix<f64>, i: usize, a: usize, v: f64) {
    let n = fx.ncols();
    if a < n {
        fx[(i, a)] = v;
    } else {
        fu[(i, a - n)] = v;
    }
}

/// Writes `∂c/∂z_a` into `cx` (a < n) or `cu`.
fn set_gradient(cx: &mut DVector<f64>, cu: &mut DVector<f64>, a: usize, v: f64) {
    let n = cx.len();
    if a < n {
        cx[a] = v;
    } else {
        cu[a - n] = v;
    }
}

/// The pairs of directions whose second derivatives a stage's passes compute: from one
/// [`Pattern`] evaluation at the stage's point (exact there: it follows the model's branches at
/// that point), or all pairs when the directions outnumber a pattern's bits.
struct Pairs {
    /// Row a: the directions b whose `∂²x⁺/∂a∂b` may be nonzero (`None`: all).
    step: Option<[u32; MAX_DIRECTIONS]>,
    /// The same for the stage cost.
    cost: Option<[u32; MAX_DIRECTIONS]>,
}

/// Fewest pairs of directions worth a [`Pattern`] pass: below, its cost (a pattern carries a
/// bit row per direction through every operation) exceeds the passes it saves — measured on
/// the cart-pole (15 pairs, 7 possible) and the two-link arm's expansion (21, 11), which
/// took 19 % and 100 % more instructions traced.
const TRACED_PAIRS: usize = 45;

/// The same for the θ-blocks' pairs `(z_a, θ_k)`, whose pattern pass carries `n + m + r`
/// directions: the URDF arm's 48 pairs traced took 9 % more instructions per learning iteration
/// than untraced (219.6 M against 201.9 M, callgrind); the quadrotor's 153 and the rocket's
/// 160 stay traced.
const TRACED_PARAM_PAIRS: usize = 90;

impl Pairs {
    /// Every pair.
    fn all() -> Self {
        Self {
            step: None,
            cost: None,
        }
    }
    /// The pairs of the step and the stage cost at the tracer's current point, over its first
    /// `directions` directions (z, then any seeded θ).
    fn traced<M: Model>(
        model: &M,
        disc: &Discretization,
        s: Stage,
        tracer: &mut Pass<Pattern>,
        directions: usize,
    ) -> Self {
        if directions > MAX_DIRECTIONS {
            return Self::all();
        }
        tracer.step(model, disc, s);
        let c = tracer.cost(model, s);
        let mut step = [0; MAX_DIRECTIONS];
        for fi in tracer.f() {
            for (row, h) in step.iter_mut().zip(&fi.hess) {
                *row |= h;
            }
        }
        Self {
            step: Some(step),
            cost: Some(c.hess),
        }
    }
    /// Whether the step (`step = true`) or the cost has a possibly nonzero `∂²/∂a∂b`.
    fn has(&self, step: bool, a: usize, b: usize) -> bool {
        let rows = if step { &self.step } else { &self.cost };
        rows.as_ref().is_none_or(|r| r[a] >> b & 1 == 1)
    }
}

/// Moves a tracer to `(x, u)`, each direction of `z` its own.
fn traced_at(tracer: &mut Pass<Pattern>, x: &[f64], u: &[f64]) {
    for (a, (zi, &v)) in tracer.z().iter_mut().zip(x.iter().chain(u)).enumerate() {
        *zi = Pattern::direction(v, a);
    }
}

/// Directions of `z` per vector pass of [`first_order_by_vectors`].
const FIRST_VECTOR: usize = 4;

/// A dual of [`FIRST_VECTOR`] directions.
type FirstVector = num_dual::DualSVec64<FIRST_VECTOR>;

/// The values, step Jacobians and cost gradient of one stage along the directions of `z` in
/// whole chunks of [`FIRST_VECTOR`], a vector dual pass per chunk (it costs ~2.5 scalar
/// passes: the values, and every sine and square root, are computed once for four
/// directions); [`first_order_by_scalars`] takes the rest.
fn first_order_by_vectors<M: Model>(
    model: &M,
    disc: &Discretization,
    s: Stage,
    v: &mut Pass<FirstVector>,
    x: &[f64],
    u: &[f64],
    e: &mut StageExpansion,
) {
    let nm = e.fx.ncols() + e.fu.ncols();
    v.at(x, u);
    for chunk in 0..nm / FIRST_VECTOR {
        let a0 = chunk * FIRST_VECTOR;
        for c in 0..FIRST_VECTOR {
            let za = v.z()[a0 + c].re;
            v.z()[a0 + c] = FirstVector::from_re(za).derivative(c);
        }
        v.step(model, disc, s);
        let cost = v.cost(model, s);
        for c in 0..FIRST_VECTOR {
            let d = |y: &FirstVector| y.eps.0.as_ref().map_or(0.0, |g| g[c]);
            for (i, fi) in v.f().iter().enumerate() {
                set_jacobian(&mut e.fx, &mut e.fu, i, a0 + c, d(fi));
            }
            set_gradient(&mut e.cx, &mut e.cu, a0 + c, d(&cost));
            let za = v.z()[a0 + c].re;
            v.z()[a0 + c] = FirstVector::from_re(za);
        }
        e.cost = cost.re;
        for (fi, vi) in e.f.iter_mut().zip(v.f()) {
            *fi = vi.re;
        }
    }
}

/// The directions of `z` that [`first_order_by_vectors`] leaves, a scalar dual pass each.
fn first_order_by_scalars<M: Model>(
    model: &M,
    disc: &Discretization,
    s: Stage,
    w: &mut Pass<Dual64>,
    x: &[f64],
    u: &[f64],
    e: &mut StageExpansion,
) {
    let nm = e.fx.ncols() + e.fu.ncols();
    w.at(x, u);
    for a in nm / FIRST_VECTOR * FIRST_VECTOR..nm {
        w.z()[a].eps = 1.0;
        w.step(model, disc, s);
        let c = w.cost(model, s);
        for (i, fi) in w.f().iter().enumerate() {
            set_jacobian(&mut e.fx, &mut e.fu, i, a, fi.eps);
        }
        set_gradient(&mut e.cx, &mut e.cu, a, c.eps);
        e.cost = c.re;
        w.z()[a].eps = 0.0;
        for (fi, wi) in e.f.iter_mut().zip(w.f()) {
            *fi = wi.re;
        }
    }
}

/// The second derivatives of one stage over the pairs `a ≤ b` of `z` that `pairs` keeps: a
/// hyper-dual pass per pair, through the step only where its pattern has the pair (the others
/// stay zero); with `step = false` the cost Hessian only.
fn second_order<M: Model>(
    model: &M,
    disc: &Discretization,
    s: Stage,
    w: &mut Pass<HyperDual64>,
    pairs: &Pairs,
    step: bool,
    e: &mut StageExpansion,
) {
    let nm = e.fx.ncols() + e.fu.ncols();
    // Differentiating every pair through step and cost, the passes a = b give the first
    // derivatives too.
    let first = step && pairs.step.is_none() && pairs.cost.is_none();
    // Zeroed as slices: nalgebra's `fill` goes entry by entry, and a rocket stage's `fzz` has
    // 3 328 entries (a sixth of its exact expansion's time).
    e.czz.as_mut_slice().fill(0.0);
    if step {
        e.fzz.as_mut_slice().fill(0.0);
    }
    for a in 0..nm {
        w.z()[a].eps1 = 1.0;
        for b in a..nm {
            let in_step = step && pairs.has(true, a, b);
            let in_cost = pairs.has(false, a, b);
            if !in_step && !in_cost {
                continue;
            }
            w.z()[b].eps2 = 1.0;
            let (ab, ba) = (a + b * nm, b + a * nm);
            if in_step {
                w.step(model, disc, s);
                for (mut fzz_i, fi) in e.fzz.column_iter_mut().zip(w.f()) {
                    fzz_i[ab] = fi.eps1eps2;
                    fzz_i[ba] = fi.eps1eps2;
                }
            }
            if in_cost {
                let c = w.cost(model, s);
                e.czz[ab] = c.eps1eps2;
                e.czz[ba] = c.eps1eps2;
                if first && a == b {
                    for (i, fi) in w.f().iter().enumerate() {
                        set_jacobian(&mut e.fx, &mut e.fu, i, a, fi.eps1);
                    }
                    set_gradient(&mut e.cx, &mut e.cu, a, c.eps1);
                    e.cost = c.re;
                }
            }
            w.z()[b].eps2 = 0.0;
        }
        w.z()[a].eps1 = 0.0;
    }
    if first {
        for (fi, wi) in e.f.iter_mut().zip(w.f()) {
            *fi = wi.re;
        }
    }
}

/// The expansions of the stages from `first` on to `order`: first derivatives by
/// [`first_orders`], second ones by [`second_order`] over the pairs a [`Pattern`] pass finds
/// (the quadrotor's step and cost have 48 of 153).
#[allow(clippy::too_many_arguments)]
fn expand<M: Model>(
    model: &M,
    disc: &Discretization,
    first: Stage,
    xs: &[DVector<f64>],
    us: &[DVector<f64>],
    p: &[f64],
    order: ExpansionOrder,
    out: &mut [StageExpansion],
) {
    let Some(e) = out.first() else { return };
    let (n, m) = (e.fx.nrows(), e.fu.ncols());
    if order == ExpansionOrder::First {
        return first_orders(model, disc, first, xs, us, p, out);
    }
    let exact = order.has_dynamics_hessians();
    if const { vector_size(M::DIRECTIONS) > 0 } {
        assert_directions::<M>(n + m);
        return sized!(
            small::expand,
            M,
            (model, disc, first, xs, us, p, exact, out)
        );
    }
    let traced = (n + m) * (n + m + 1) / 2 >= TRACED_PAIRS;
    // The passes this order needs (each one allocation, made once per call).
    let mut tracer = traced.then(|| Pass::<Pattern>::new(n, m, p));
    let mut w2 = Pass::<HyperDual64>::new(n, m, p);
    // An exact expansion over every pair has the first derivatives from its passes; with
    // `Hessians` they are in `out` already.
    let first_done = order == ExpansionOrder::Hessians;
    if (!exact || traced) && !first_done {
        first_orders(model, disc, first, xs, us, p, out);
    }
    for (t, e) in out.iter_mut().enumerate() {
        let s = first.after(t, disc.dt);
        let (x, u) = (xs[t].as_slice(), us[t].as_slice());
        let pairs = match &mut tracer {
            Some(tracer) => {
                traced_at(tracer, x, u);
                Pairs::traced(model, disc, s, tracer, n + m)
            }
            None => Pairs::all(),
        };
        w2.at(x, u);
        second_order(model, disc, s, &mut w2, &pairs, exact, e);
    }
}

/// The values and first derivatives of the stages from `first` on: the vector passes of every
/// stage ([`first_order_by_vectors`]), then the scalar ones ([`first_order_by_scalars`]). One
/// kind of pass at a time keeps its code in the instruction cache.
fn first_orders<M: Model>(
    model: &M,
    disc: &Discretization,
    first: Stage,
    xs: &[DVector<f64>],
    us: &[DVector<f64>],
    p: &[f64],
    out: &mut [StageExpansion],
) {
    let Some(e) = out.first() else { return };
    let (n, m) = (e.fx.nrows(), e.fu.ncols());
    if n + m >= FIRST_VECTOR {
        let mut v = Pass::<FirstVector>::new(n, m, p);
        for (t, e) in out.iter_mut().enumerate() {
            let (x, u) = (xs[t].as_slice(), us[t].as_slice());
            first_order_by_vectors(model, disc, first.after(t, disc.dt), &mut v, x, u, e);
        }
    }
    if (n + m) % FIRST_VECTOR > 0 {
        let mut w = Pass::<Dual64>::new(n, m, p);
        for (t, e) in out.iter_mut().enumerate() {
            let (x, u) = (xs[t].as_slice(), us[t].as_slice());
            first_order_by_scalars(model, disc, first.after(t, disc.dt), &mut w, x, u, e);
        }
    }
}

/// The θ-blocks of the stages from `first` on: a dual pass per parameter `θ_k` the step
/// depends on gives `∂f/∂θ_k`, and a hyper-dual pass per pair `(z_a, θ_k)` gives
/// `∂²H/∂z_a∂θ_k` (of `H = c + λᵀf`), through the step only where it may depend on the pair.
/// With enough pairs a [`Pattern`] pass finds which; with few, a [`Dependence`] pass finds the
/// parameters the step does not depend on at all (cost weights), whose pairs skip the step,
/// and those the stage cost does not depend on (e.g. masses), whose pairs skip the cost.
#[allow(clippy::too_many_arguments)]
fn param_stages<M: Model>(
    model: &M,
    disc: &Discretization,
    first: Stage,
    xs: &[DVector<f64>],
    us: &[DVector<f64>],
    p: &[f64],
    lam: &[DVector<f64>],
    wrt: &[usize],
    out: &mut [ParamBlocks],
) {
    let Some(b) = out.first() else { return };
    let (n, m) = (b.fp.nrows(), b.hup.nrows());
    let (nm, r) = (n + m, wrt.len());
    if const { vector_size(M::DIRECTIONS) > 0 } {
        assert_directions::<M>(nm);
        for (i, cols) in wrt.chunks(small::PARAM_CHUNK).enumerate() {
            let c0 = i * small::PARAM_CHUNK;
            sized!(
                small::param_stages,
                M,
                (model, disc, first, xs, us, p, lam, cols, c0, out)
            );
        }
        return;
    }
    let mut w1 = Pass::<Dual64>::new(n, m, p);
    let mut w2 = Pass::<HyperDual64>::new(n, m, p);
    let paired = nm + r <= MAX_DIRECTIONS && nm * r >= TRACED_PARAM_PAIRS;
    let mut tracer = paired.then(|| Pass::<Pattern>::new(n, m, p));
    let mut deps = (!paired && r <= MAX_DIRECTIONS).then(|| {
        let mut d = Pass::<Dependence>::new(n, m, p);
        for (j, &k) in wrt.iter().enumerate() {
            d.p()[k] = Dependence::direction(p[k], j);
        }
        d
    });
    for (t, blk) in out.iter_mut().enumerate() {
        let s = first.after(t, disc.dt);
        let (x, u) = (xs[t].as_slice(), us[t].as_slice());
        // Pairs, and bit j: the step (the stage cost) may depend on θ_wrt[j].
        let (pairs, step_deps, cost_deps) = if let Some(tracer) = &mut tracer {
            traced_at(tracer, x, u);
            for (j, &k) in wrt.iter().enumerate() {
                tracer.p()[k] = Pattern::direction(p[k], nm + j);
            }
            let pairs = Pairs::traced(model, disc, s, tracer, nm + r);
            for &k in wrt {
                tracer.p()[k] = Pattern::constant(p[k]);
            }
            let deps = tracer.f().iter().fold(0, |d, fi| d | fi.dep) >> nm;
            (pairs, deps, u32::MAX)
        } else if let Some(d) = &mut deps {
            d.at(x, u);
            d.step(model, disc, s);
            let step_deps = d.f().iter().fold(0, |d, fi| d | fi.dep);
            (Pairs::all(), step_deps, d.cost(model, s).dep)
        } else {
            (Pairs::all(), u32::MAX, u32::MAX)
        };
        w1.at(x, u);
        w2.at(x, u);
        for (j, &k) in wrt.iter().enumerate() {
            let col = nm + j;
            let in_step = j >= MAX_DIRECTIONS || step_deps >> j & 1 == 1;
            blk.fp.column_mut(j).fill(0.0);
            if in_step {
                w1.p()[k].eps = 1.0;
                w1.step(model, disc, s);
                for (i, fi) in w1.f().iter().enumerate() {
                    blk.fp[(i, j)] = fi.eps;
                }
                w1.p()[k].eps = 0.0;
            }
            w2.p()[k].eps2 = 1.0;
            for a in 0..nm {
                let through_step = in_step && pairs.has(true, a, col);
                let through_cost =
                    (j >= MAX_DIRECTIONS || cost_deps >> j & 1 == 1) && pairs.has(false, a, col);
                let mut h_ak = 0.0;
                if through_step || through_cost {
                    w2.z()[a].eps1 = 1.0;
                    if through_cost {
                        h_ak = w2.cost(model, s).eps1eps2;
                    }
                    if through_step {
                        w2.step(model, disc, s);
                        let ham = w2.f().iter().zip(lam[t].iter());
                        h_ak = ham.fold(h_ak, |h, (fi, li)| h + fi.eps1eps2 * li);
                    }
                    w2.z()[a].eps1 = 0.0;
                }
                if a < n {
                    blk.hxp[(a, j)] = h_ak;
                } else {
                    blk.hup[(a - n, j)] = h_ak;
                }
            }
            w2.p()[k].eps2 = 0.0;
        }
    }
}

/// The most directions ([`Model::DIRECTIONS`]) a model is differentiated with vector duals
/// for: up to 6, one evaluation carrying every direction (a 6-direction second-order dual is 43
/// numbers) costs less than the `(n+m)(n+m+1)/2` scalar passes and their per-pass overhead —
/// the cart-pole's exact expansion 1.6×, its Gauss–Newton one 2× (criterion).
const MAX_VECTOR: usize = 6;

/// The vector-dual size of a model of `directions` ([`Model::DIRECTIONS`]): exactly its
/// `n + m` up to [`MAX_VECTOR`], else 0 (scalar passes, also for sizes known only at run time).
const fn vector_size(directions: Option<usize>) -> usize {
    match directions {
        Some(k) if k <= MAX_VECTOR => k,
        _ => 0,
    }
}

/// A model's [`Model::DIRECTIONS`] is its `n + m`: the vector-dual kernels index by it.
fn assert_directions<M: Model>(nm: usize) {
    assert_eq!(
        M::DIRECTIONS,
        Some(nm),
        "`Model::DIRECTIONS` of `{}` is not its n + m",
        std::any::type_name::<M>()
    );
}

/// `$kernel::<M, K>($args)` with `K` the vector size of `M` (1 to [`MAX_VECTOR`]). Each branch
/// is an `if const`, so only the model's own size is compiled for it.
macro_rules! sized {
    ($($kernel:ident)::+, $M:ty, ($($arg:expr),*)) => {{
        const fn is<M: Model>(k: usize) -> bool {
            vector_size(M::DIRECTIONS) == k
        }
        if const { is::<$M>(1) } {
            $($kernel)::+::<$M, 1>($($arg),*)
        } else if const { is::<$M>(2) } {
            $($kernel)::+::<$M, 2>($($arg),*)
        } else if const { is::<$M>(3) } {
            $($kernel)::+::<$M, 3>($($arg),*)
        } else if const { is::<$M>(4) } {
            $($kernel)::+::<$M, 4>($($arg),*)
        } else if const { is::<$M>(5) } {
            $($kernel)::+::<$M, 5>($($arg),*)
        } else {
            $($kernel)::+::<$M, MAX_VECTOR>($($arg),*)
        }
    }};
}
use sized;

/// Vector-dual kernels for models of at most [`MAX_VECTOR`] directions.
mod small {
    use super::*;
    use nalgebra::Const;
    use num_dual::{Derivative, Dual2SVec64, DualSVec64, HyperDualSVec64};

    /// Parameter columns per hyper-dual evaluation of the θ-blocks.
    pub(super) const PARAM_CHUNK: usize = 8;

    /// [`expand_stages`] (`exact`) or [`expand_stages_gn`] with `K` directions.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn expand<M: Model, const K: usize>(
        model: &M,
        disc: &Discretization,
        first: Stage,
        xs: &[DVector<f64>],
        us: &[DVector<f64>],
        p: &[f64],
        exact: bool,
        out: &mut [StageExpansion],
    ) {
        if exact {
            expand_stages::<M, K>(model, disc, first, xs, us, p, out)
        } else {
            expand_stages_gn::<M, K>(model, disc, first, xs, us, p, out)
        }
    }

    /// Copies the leading `nm`×`nm` block of a K×K dual Hessian (or zeros) into `dst`, column-major.
    pub(super) fn copy_hessian<const K: usize>(
        h: &Derivative<f64, Const<K>, Const<K>>,
        nm: usize,
        dst: &mut [f64],
    ) {
        match &h.0 {
            Some(h) => {
                for b in 0..nm {
                    for a in 0..nm {
                        dst[a + b * nm] = h[(a, b)];
                    }
                }
            }
            None => dst[..nm * nm].fill(0.0),
        }
    }

    /// One evaluation point in vector duals `D` of `K` directions, on the stack: `z = (x, u)`,
    /// the step's `x⁺` and the integrator's scratch (the vector-dual [`Pass`]).
    struct VecPass<D, const K: usize> {
        n: usize,
        nm: usize,
        z: [D; K],
        f: [D; K],
        scratch: [[D; K]; 4],
    }

    impl<D: Scalar, const K: usize> VecPass<D, K> {
        fn new(n: usize, m: usize) -> Self {
            let zero = D::from(0.0);
            Self {
                n,
                nm: n + m,
                z: [zero; K],
                f: [zero; K],
                scratch: [[zero; K]; 4],
            }
        }
        /// Moves to `(x, u)`, direction `a` of `z` being `seed(z_a, a)`.
        fn at(&mut self, x: &DVector<f64>, u: &DVector<f64>, seed: impl Fn(f64, usize) -> D) {
            for (a, (zi, &v)) in self.z.iter_mut().zip(x.iter().chain(u.iter())).enumerate() {
                *zi = seed(v, a);
            }
        }
        /// The step of stage `s` from the point, into [`VecPass::f`].
        fn step<M: Model>(&mut self, model: &M, disc: &Discretization, s: Stage, p: &[D]) {
            let (x, u) = self.z[..self.nm].split_at(self.n);
            let (f, scratch) = (&mut self.f[..self.n], self.scratch.as_flattened_mut());
            step_into(model, disc, s, x, u, p, f, scratch);
        }
        /// The last step's `x⁺`.
        fn f(&self) -> &[D] {
            &self.f[..self.n]
        }
        /// The stage cost of stage `s` at the point.
        fn cost<M: Model>(&self, model: &M, s: Stage, p: &[D]) -> D {
            let (x, u) = self.z[..self.nm].split_at(self.n);
            model.stage_cost(s, x, u, p)
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn expand_stages<M: Model, const K: usize>(
        model: &M,
        disc: &Discretization,
        first: Stage,
        xs: &[DVector<f64>],
        us: &[DVector<f64>],
        p: &[f64],
        out: &mut [StageExpansion],
    ) {
        type D<const K: usize> = Dual2SVec64<K>;
        let (n, m) = (out[0].fx.nrows(), out[0].fu.ncols());
        let nm = n + m;
        let pd: Vec<D<K>> = p.iter().map(|&v| D::<K>::from_re(v)).collect();
        let mut w = VecPass::<D<K>, K>::new(n, m);
        for (t, e) in out.iter_mut().enumerate() {
            let s = first.after(t, disc.dt);
            w.at(&xs[t], &us[t], |v, a| D::<K>::from_re(v).derivative(a));
            w.step(model, disc, s, &pd);
            let c = w.cost(model, s, &pd);
            e.cost = c.re;
            match &c.v1.0 {
                Some(g) => {
                    for i in 0..n {
                        e.cx[i] = g[i];
                    }
                    for j in 0..m {
                        e.cu[j] = g[n + j];
                    }
                }
                None => {
                    e.cx.fill(0.0);
                    e.cu.fill(0.0);
                }
            }
            copy_hessian(&c.v2, nm, e.czz.as_mut_slice());
            let fzz = e.fzz.as_mut_slice();
            for (i, fi) in w.f().iter().enumerate() {
                e.f[i] = fi.re;
                match &fi.v1.0 {
                    Some(g) => {
                        for j in 0..n {
                            e.fx[(i, j)] = g[j];
                        }
                        for j in 0..m {
                            e.fu[(i, j)] = g[n + j];
                        }
                    }
                    None => {
                        e.fx.row_mut(i).fill(0.0);
                        e.fu.row_mut(i).fill(0.0);
                    }
                }
                copy_hessian(&fi.v2, nm, &mut fzz[i * nm * nm..(i + 1) * nm * nm]);
            }
        }
    }

    /// [`expand_stages`] without the dynamics Hessians.
    pub(super) fn expand_stages_gn<M: Model, const K: usize>(
        model: &M,
        disc: &Discretization,
        first: Stage,
        xs: &[DVector<f64>],
        us: &[DVector<f64>],
        p: &[f64],
        out: &mut [StageExpansion],
    ) {
        type D1<const K: usize> = DualSVec64<K>;
        type D2<const K: usize> = Dual2SVec64<K>;
        let (n, m) = (out[0].fx.nrows(), out[0].fu.ncols());
        let nm = n + m;
        let pd1: Vec<D1<K>> = p.iter().map(|&v| D1::<K>::from_re(v)).collect();
        let pd2: Vec<D2<K>> = p.iter().map(|&v| D2::<K>::from_re(v)).collect();
        // First order through the step, second through the cost.
        let mut w1 = VecPass::<D1<K>, K>::new(n, m);
        let mut w2 = VecPass::<D2<K>, K>::new(n, m);
        for (t, e) in out.iter_mut().enumerate() {
            let s = first.after(t, disc.dt);
            w1.at(&xs[t], &us[t], |v, a| D1::<K>::from_re(v).derivative(a));
            w1.step(model, disc, s, &pd1);
            w2.at(&xs[t], &us[t], |v, a| D2::<K>::from_re(v).derivative(a));
            let c = w2.cost(model, s, &pd2);
            e.cost = c.re;
            for i in 0..n {
                e.cx[i] = c.v1.0.as_ref().map_or(0.0, |g| g[i]);
            }
            for j in 0..m {
                e.cu[j] = c.v1.0.as_ref().map_or(0.0, |g| g[n + j]);
            }
            copy_hessian(&c.v2, nm, e.czz.as_mut_slice());
            for (i, fi) in w1.f().iter().enumerate() {
                e.f[i] = fi.re;
                let g = |j: usize| fi.eps.0.as_ref().map_or(0.0, |g| g[j]);
                for j in 0..n {
                    e.fx[(i, j)] = g(j);
                }
                for j in 0..m {
                    e.fu[(i, j)] = g(n + j);
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn param_stages<M: Model, const K: usize>(
        model: &M,
        disc: &Discretization,
        first: Stage,
        xs: &[DVector<f64>],
        us: &[DVector<f64>],
        p: &[f64],
        lam: &[DVector<f64>],
        cols: &[usize],
        c0: usize,
        out: &mut [ParamBlocks],
    ) {
        type D<const K: usize> = HyperDualSVec64<K, PARAM_CHUNK>;
        let (n, m) = (out[0].fp.nrows(), out[0].hup.nrows());
        let nm = n + m;
        let mut pd: Vec<D<K>> = p.iter().map(|&v| D::<K>::from_re(v)).collect();
        for (j, &i) in cols.iter().enumerate() {
            pd[i] = pd[i].derivative2(j);
        }
        let mut w = VecPass::<D<K>, K>::new(n, m);
        for (t, blk) in out.iter_mut().enumerate() {
            let s = first.after(t, disc.dt);
            w.at(&xs[t], &us[t], |v, a| D::<K>::from_re(v).derivative1(a));
            w.step(model, disc, s, &pd);
            let mut ham = w.cost(model, s, &pd);
            for (fi, &li) in w.f().iter().zip(lam[t].iter()) {
                ham += *fi * li;
            }
            for (i, fi) in w.f().iter().enumerate() {
                for j in 0..cols.len() {
                    blk.fp[(i, c0 + j)] = fi.eps2.0.as_ref().map_or(0.0, |g| g[j]);
                }
            }
            for j in 0..cols.len() {
                for a in 0..nm {
                    let v = ham.eps1eps2.0.as_ref().map_or(0.0, |h| h[(a, j)]);
                    if a < n {
                        blk.hxp[(a, c0 + j)] = v;
                    } else {
                        blk.hup[(a - n, c0 + j)] = v;
                    }
                }
            }
        }
    }
}
