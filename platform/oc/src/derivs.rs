//! Exact derivatives of a generic [`Model`] through num-dual, behind the object-safe
//! [`DynModel`] interface that solvers and plugins use.
//!
//! * [`StageExpansion`]: one evaluation of the step map and stage cost with second-order dual
//!   numbers over `z = (x, u)` gives `F, G`, the cost gradient, the cost Hessian and the Hessian
//!   of every component of `f`. The Hamiltonian Hessian `H_zz = c_zz + Σ λ_i ∂²f_i` is then a
//!   contraction for any costate — DDP, iLQR and the costates all use one expansion per iterate.
//! * [`ParamBlocks`]: the θ-blocks `E = ∂f/∂θ`, `H_xθ`, `H_uθ` by num-dual's hyper-dual numbers
//!   (first direction set z, second θ), so only the mixed block `∂²H/∂z∂θ` is formed, never
//!   `∂²H/∂θ²`.
//!
//! Dual numbers of static size are `Copy` and allocation-free; their size is the smallest of the
//! model's declared [`Model::Directions`] that holds `n + m` (unused directions stay zero), and
//! parameter columns are done in chunks of [`PARAM_CHUNK`].

use crate::directions::{dispatch, Kernel};
use crate::discretize::{step, step_into, Discretization};
use crate::model::{Model, ModelInfo, Stage};
use nalgebra::{
    Const, DMatrix, DVector, DVectorView, DVectorViewMut, Dim, IsContiguous, Matrix, RawStorage,
    RawStorageMut, U1,
};
use num_dual::{Derivative, Dual2SVec64, DualSVec64, HyperDualSVec64};

/// Parameter columns per hyper-dual evaluation of the θ-blocks.
pub const PARAM_CHUNK: usize = 8;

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
    /// Second-order expansions of stages `t = 0..out.len()` (at [`Discretization::stage`]`(t)`)
    /// at `(x[t], u[t])`, written into
    /// `out` (entries made by [`StageExpansion::zeros`]). One pass, no θ directions. With
    /// `dynamics_hessians = false` (Gauss–Newton) the dynamics are differentiated to first order
    /// only — much cheaper — and `fzz` is left as it was.
    fn stage_expansions(
        &self,
        disc: &Discretization,
        x: &[DVector<f64>],
        u: &[DVector<f64>],
        p: &[f64],
        dynamics_hessians: bool,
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
            let d0 = self.stage_derivs(disc, s, xt, ut, p, &lam, &[]);
            let h0 = hessian(&d0);
            e.czz.copy_from_slice(h0.as_slice());
            if dynamics_hessians {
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
        expansions(self, disc, s, &xs, &us, p, true, &mut e);
        let [e] = e;
        let mut pb = [ParamBlocks::zeros(n, m, r)];
        blocks(self, disc, s, &xs, &us, p, &lam, wrt, &mut pb);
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
        let mut out = dispatch::<M::Directions, _>(n, "n", FinalSecond { model: self, x, p });
        out.hxp = DMatrix::zeros(n, wrt.len());
        for (i, cols) in wrt.chunks(PARAM_CHUNK).enumerate() {
            let hxp = &mut out.hxp;
            let c0 = i * PARAM_CHUNK;
            let kernel = FinalMixed {
                model: self,
                x,
                p,
                cols,
                c0,
                hxp,
            };
            dispatch::<M::Directions, _>(n, "n", kernel);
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
        let nm = x.len() + u.len();
        let kernel = StageFirst {
            model: self,
            disc,
            s,
            x,
            u,
            p,
        };
        let mut out = dispatch::<M::Directions, _>(nm, "n + m", kernel);
        out.fp = DMatrix::zeros(x.len(), wrt.len());
        for (i, cols) in wrt.chunks(PARAM_CHUNK).enumerate() {
            step_param_jacobian(self, disc, s, x, u, p, cols, i * PARAM_CHUNK, &mut out.fp);
        }
        out
    }
    fn stage_expansions(
        &self,
        disc: &Discretization,
        x: &[DVector<f64>],
        u: &[DVector<f64>],
        p: &[f64],
        dynamics_hessians: bool,
        out: &mut [StageExpansion],
    ) {
        expansions(self, disc, disc.stage(0), x, u, p, dynamics_hessians, out)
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
        blocks(self, disc, disc.stage(0), x, u, p, lam_next, wrt, out)
    }
}

/// [`DynModel::stage_expansions`] of the stages from `first` on.
#[allow(clippy::too_many_arguments)]
fn expansions<M: Model>(
    model: &M,
    disc: &Discretization,
    first: Stage,
    x: &[DVector<f64>],
    u: &[DVector<f64>],
    p: &[f64],
    exact: bool,
    out: &mut [StageExpansion],
) {
    let Some(e) = out.first() else { return };
    let nm = e.fx.nrows() + e.fu.ncols();
    let kernel = Expand {
        model,
        disc,
        first,
        x,
        u,
        p,
        exact,
        out,
    };
    dispatch::<M::Directions, _>(nm, "n + m", kernel)
}

/// [`DynModel::param_blocks`] of the stages from `first` on.
#[allow(clippy::too_many_arguments)]
fn blocks<M: Model>(
    model: &M,
    disc: &Discretization,
    first: Stage,
    x: &[DVector<f64>],
    u: &[DVector<f64>],
    p: &[f64],
    lam: &[DVector<f64>],
    wrt: &[usize],
    out: &mut [ParamBlocks],
) {
    let Some(b) = out.first() else { return };
    let nm = b.fp.nrows() + b.hup.nrows();
    for (i, cols) in wrt.chunks(PARAM_CHUNK).enumerate() {
        let (c0, out) = (i * PARAM_CHUNK, &mut *out);
        let kernel = Params {
            model,
            disc,
            first,
            x,
            u,
            p,
            lam,
            cols,
            c0,
            out,
        };
        dispatch::<M::Directions, _>(nm, "n + m", kernel);
    }
}

/// A [`Kernel`] `$name` that calls `$f::<M, K>(model, args…)` with the arguments it holds.
macro_rules! kernel {
    ($name:ident => $f:ident -> $out:ty { $($arg:ident: $ty:ty),* $(,)? }) => {
        struct $name<'a, M> {
            model: &'a M,
            $($arg: $ty),*
        }
        impl<M: Model> Kernel for $name<'_, M> {
            type Output = $out;
            fn run<const K: usize>(self) -> $out {
                $f::<M, K>(self.model, $(self.$arg),*)
            }
        }
    };
}

kernel!(Expand => expand -> () {
    disc: &'a Discretization,
    first: Stage,
    x: &'a [DVector<f64>],
    u: &'a [DVector<f64>],
    p: &'a [f64],
    exact: bool,
    out: &'a mut [StageExpansion],
});
kernel!(Params => param_stages -> () {
    disc: &'a Discretization,
    first: Stage,
    x: &'a [DVector<f64>],
    u: &'a [DVector<f64>],
    p: &'a [f64],
    lam: &'a [DVector<f64>],
    cols: &'a [usize],
    c0: usize,
    out: &'a mut [ParamBlocks],
});
kernel!(FinalSecond => final_second -> FinalDerivs { x: &'a [f64], p: &'a [f64] });
kernel!(FinalMixed => final_mixed -> () {
    x: &'a [f64],
    p: &'a [f64],
    cols: &'a [usize],
    c0: usize,
    hxp: &'a mut DMatrix<f64>,
});
kernel!(StageFirst => stage_first -> StageJacobian {
    disc: &'a Discretization,
    s: Stage,
    x: &'a [f64],
    u: &'a [f64],
    p: &'a [f64],
});

/// Copies the leading `nm`×`nm` block of a K×K dual Hessian (or zeros) into `dst`, column-major.
fn copy_hessian<const K: usize>(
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

/// [`expand_stages`] (`exact`) or [`expand_stages_gn`].
#[allow(clippy::too_many_arguments)]
fn expand<M: Model, const K: usize>(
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

fn expand_stages<M: Model, const K: usize>(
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
    let zero = D::<K>::from_re(0.0);
    let mut z = [zero; K];
    let mut f = [zero; K];
    let mut scratch = [[zero; K]; 4];
    for (t, e) in out.iter_mut().enumerate() {
        let s = first.after(t, disc.dt);
        for i in 0..n {
            z[i] = D::<K>::from_re(xs[t][i]).derivative(i);
        }
        for j in 0..m {
            z[n + j] = D::<K>::from_re(us[t][j]).derivative(n + j);
        }
        let (x, u) = z[..nm].split_at(n);
        step_into(
            model,
            disc,
            s,
            x,
            u,
            &pd,
            &mut f[..n],
            scratch.as_flattened_mut(),
        );
        let c = model.stage_cost(s, x, u, &pd);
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
        for (i, fi) in f[..n].iter().enumerate() {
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

/// [`expand_stages`] without the dynamics Hessians: first-order duals through the dynamics,
/// second-order ones through the stage cost only.
fn expand_stages_gn<M: Model, const K: usize>(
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
    let zero1 = D1::<K>::from_re(0.0);
    let zero2 = D2::<K>::from_re(0.0);
    let (mut z1, mut z2) = ([zero1; K], [zero2; K]);
    let mut f = [zero1; K];
    let mut scratch = [[zero1; K]; 4];
    for (t, e) in out.iter_mut().enumerate() {
        let s = first.after(t, disc.dt);
        for i in 0..nm {
            let v = if i < n { xs[t][i] } else { us[t][i - n] };
            z1[i] = D1::<K>::from_re(v).derivative(i);
            z2[i] = D2::<K>::from_re(v).derivative(i);
        }
        let (x, u) = z1[..nm].split_at(n);
        step_into(
            model,
            disc,
            s,
            x,
            u,
            &pd1,
            &mut f[..n],
            scratch.as_flattened_mut(),
        );
        let (x2, u2) = z2[..nm].split_at(n);
        let c = model.stage_cost(s, x2, u2, &pd2);
        e.cost = c.re;
        for i in 0..n {
            e.cx[i] = c.v1.0.as_ref().map_or(0.0, |g| g[i]);
        }
        for j in 0..m {
            e.cu[j] = c.v1.0.as_ref().map_or(0.0, |g| g[n + j]);
        }
        copy_hessian(&c.v2, nm, e.czz.as_mut_slice());
        for (i, fi) in f[..n].iter().enumerate() {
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
fn param_stages<M: Model, const K: usize>(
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
    let zero = D::<K>::from_re(0.0);
    let mut z = [zero; K];
    let mut f = [zero; K];
    let mut scratch = [[zero; K]; 4];
    for (t, blk) in out.iter_mut().enumerate() {
        let s = first.after(t, disc.dt);
        for i in 0..n {
            z[i] = D::<K>::from_re(xs[t][i]).derivative1(i);
        }
        for j in 0..m {
            z[n + j] = D::<K>::from_re(us[t][j]).derivative1(n + j);
        }
        let (x, u) = z[..nm].split_at(n);
        step_into(
            model,
            disc,
            s,
            x,
            u,
            &pd,
            &mut f[..n],
            scratch.as_flattened_mut(),
        );
        let mut ham = model.stage_cost(s, x, u, &pd);
        for (fi, &li) in f[..n].iter().zip(lam[t].iter()) {
            ham += *fi * li;
        }
        for (i, fi) in f[..n].iter().enumerate() {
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

fn final_second<M: Model, const K: usize>(model: &M, x: &[f64], p: &[f64]) -> FinalDerivs {
    type D<const K: usize> = Dual2SVec64<K>;
    let n = x.len();
    let zero = D::<K>::from_re(0.0);
    let mut xd = [zero; K];
    for i in 0..n {
        xd[i] = D::<K>::from_re(x[i]).derivative(i);
    }
    let pd: Vec<D<K>> = p.iter().map(|&v| D::<K>::from_re(v)).collect();
    let h = model.final_cost(&xd[..n], &pd);
    let mut hxx = DMatrix::zeros(n, n);
    copy_hessian(&h.v2, n, hxx.as_mut_slice());
    FinalDerivs {
        cost: h.re,
        hx: DVector::from_fn(n, |i, _| h.v1.0.as_ref().map_or(0.0, |g| g[i])),
        hxx,
        hxp: DMatrix::zeros(n, 0),
    }
}

fn final_mixed<M: Model, const K: usize>(
    model: &M,
    x: &[f64],
    p: &[f64],
    cols: &[usize],
    c0: usize,
    hxp: &mut DMatrix<f64>,
) {
    type D<const K: usize> = HyperDualSVec64<K, PARAM_CHUNK>;
    let n = x.len();
    let zero = D::<K>::from_re(0.0);
    let mut xd = [zero; K];
    for i in 0..n {
        xd[i] = D::<K>::from_re(x[i]).derivative1(i);
    }
    let mut pd: Vec<D<K>> = p.iter().map(|&v| D::<K>::from_re(v)).collect();
    for (j, &i) in cols.iter().enumerate() {
        pd[i] = pd[i].derivative2(j);
    }
    let h = model.final_cost(&xd[..n], &pd);
    for j in 0..cols.len() {
        for a in 0..n {
            hxp[(a, c0 + j)] = h.eps1eps2.0.as_ref().map_or(0.0, |m| m[(a, j)]);
        }
    }
}

/// The step Jacobians and cost gradient of one stage (first-order duals over `z = (x, u)`);
/// `fp` is left empty.
fn stage_first<M: Model, const K: usize>(
    model: &M,
    disc: &Discretization,
    s: Stage,
    x: &[f64],
    u: &[f64],
    p: &[f64],
) -> StageJacobian {
    type D<const K: usize> = DualSVec64<K>;
    let (n, m) = (x.len(), u.len());
    let nm = n + m;
    let zero = D::<K>::from_re(0.0);
    let mut z = [zero; K];
    for i in 0..n {
        z[i] = D::<K>::from_re(x[i]).derivative(i);
    }
    for j in 0..m {
        z[n + j] = D::<K>::from_re(u[j]).derivative(n + j);
    }
    let pd: Vec<D<K>> = p.iter().map(|&v| D::<K>::from_re(v)).collect();
    let (xd, ud) = z[..nm].split_at(n);
    let mut f = [zero; K];
    let mut scratch = [[zero; K]; 4];
    step_into(
        model,
        disc,
        s,
        xd,
        ud,
        &pd,
        &mut f[..n],
        scratch.as_flattened_mut(),
    );
    let c = model.stage_cost(s, xd, ud, &pd);
    let g = |d: &D<K>, j: usize| d.eps.0.as_ref().map_or(0.0, |v| v[j]);
    StageJacobian {
        f: DVector::from_fn(n, |i, _| f[i].re),
        cost: c.re,
        cx: DVector::from_fn(n, |i, _| g(&c, i)),
        cu: DVector::from_fn(m, |i, _| g(&c, n + i)),
        fx: DMatrix::from_fn(n, n, |i, j| g(&f[i], j)),
        fu: DMatrix::from_fn(n, m, |i, j| g(&f[i], n + j)),
        fp: DMatrix::zeros(n, 0),
    }
}

/// Columns `c0..c0 + cols.len()` of `∂f/∂θ` (θ_cols, at most [`PARAM_CHUNK`] of them) into `fp`:
/// one step with dual directions in θ only, the same size for every model.
#[allow(clippy::too_many_arguments)]
fn step_param_jacobian<M: Model>(
    model: &M,
    disc: &Discretization,
    s: Stage,
    x: &[f64],
    u: &[f64],
    p: &[f64],
    cols: &[usize],
    c0: usize,
    fp: &mut DMatrix<f64>,
) {
    type D = DualSVec64<PARAM_CHUNK>;
    let n = x.len();
    let xd: Vec<D> = x.iter().map(|&v| D::from_re(v)).collect();
    let ud: Vec<D> = u.iter().map(|&v| D::from_re(v)).collect();
    let mut pd: Vec<D> = p.iter().map(|&v| D::from_re(v)).collect();
    for (j, &i) in cols.iter().enumerate() {
        pd[i] = pd[i].derivative(j);
    }
    let zero = D::from_re(0.0);
    let (mut f, mut scratch) = (vec![zero; n], vec![zero; 4 * n]);
    step_into(model, disc, s, &xd, &ud, &pd, &mut f, &mut scratch);
    for (i, fi) in f.iter().enumerate() {
        for j in 0..cols.len() {
            fp[(i, c0 + j)] = fi.eps.0.as_ref().map_or(0.0, |g| g[j]);
        }
    }
}
