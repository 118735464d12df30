//! Exact derivatives of a generic [`Model`] through num-dual, behind the object-safe
//! [`DynModel`] interface that solvers and plugins use.
//!
//! One evaluation of the step map and stage cost with second-order dual numbers over
//! `z = (x, u, θ_w)` (θ_w: the parameters asked for) yields the step Jacobians `F, G, E`, the
//! cost gradient and the Hessian of the Hamiltonian `H = c + λ⁺ᵀ f`. Dual numbers of static size
//! are `Copy` and allocation-free; the size is picked at run time from a few buckets (unused
//! directions stay zero), and parameter columns beyond the largest bucket are done in chunks.

use crate::discretize::{step, Discretization};
use crate::model::{Model, ModelInfo};
use nalgebra::{DMatrix, DVector};
use num_dual::{Derivative, Dual2SVec64, DualSVec64};

/// Largest number of second-order dual directions per evaluation.
const MAX_SECOND: usize = 32;
/// Largest number of first-order dual directions per evaluation.
const MAX_FIRST: usize = 64;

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

/// Object-safe face of a [`Model`]; implemented for every model, so solvers take
/// `&dyn DynModel` and never know which system they drive.
///
/// `wrt` lists the parameter indices to differentiate with respect to (θ_w); the returned
/// θ-blocks have one column per entry, in that order.
pub trait DynModel: Send + Sync {
    /// Variable names and dimensions.
    fn info(&self) -> &ModelInfo;
    /// Continuous-time dynamics `ẋ = f_c(x, u, θ)`.
    fn dynamics(&self, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64>;
    /// Discrete step `x⁺ = f(x, u, θ)`.
    fn step(&self, disc: &Discretization, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64>;
    /// Stage cost `c(x, u, θ)`.
    fn stage_cost(&self, x: &[f64], u: &[f64], p: &[f64]) -> f64;
    /// Final cost `h(x, θ)`.
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64;
    /// Step Jacobians, cost gradient and Hamiltonian Hessian blocks of one stage.
    #[allow(clippy::too_many_arguments)]
    fn stage_derivs(
        &self,
        disc: &Discretization,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        lam_next: &[f64],
        wrt: &[usize],
    ) -> StageDerivs;
    /// Final-cost gradient and Hessian blocks.
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs;
    /// Step Jacobians and cost gradient only (first-order duals: cheaper).
    fn stage_jacobian(
        &self,
        disc: &Discretization,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        wrt: &[usize],
    ) -> StageJacobian;
}

/// Calls `$f::<$k>(args)` for the smallest bucket `$k` that holds `$size` directions.
macro_rules! by_bucket {
    ($size:expr, $f:ident, [$($k:literal),*], $args:tt) => {{
        let size = $size;
        $( if size <= $k { return $f::<_, $k> $args; } )*
        unreachable!("size {size} exceeds the largest bucket")
    }};
}

impl<M: Model> DynModel for M {
    fn info(&self) -> &ModelInfo {
        Model::info(self)
    }
    fn dynamics(&self, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64> {
        let mut dx = vec![0.0; x.len()];
        Model::dynamics(self, x, u, p, &mut dx);
        DVector::from_vec(dx)
    }
    fn step(&self, disc: &Discretization, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64> {
        DVector::from_vec(step(self, disc, x, u, p))
    }
    fn stage_cost(&self, x: &[f64], u: &[f64], p: &[f64]) -> f64 {
        Model::stage_cost(self, x, u, p)
    }
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64 {
        Model::final_cost(self, x, p)
    }
    fn stage_derivs(
        &self,
        disc: &Discretization,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        lam_next: &[f64],
        wrt: &[usize],
    ) -> StageDerivs {
        let nm = x.len() + u.len();
        assert!(
            nm < MAX_SECOND,
            "n + m = {nm} is beyond the engine's {MAX_SECOND} directions"
        );
        let chunk = MAX_SECOND - nm;
        let mut out =
            stage_second_bucket(self, disc, x, u, p, lam_next, &wrt[..wrt.len().min(chunk)]);
        if wrt.len() > chunk {
            out.fp.resize_mut(x.len(), wrt.len(), 0.0);
            out.hxp.resize_mut(x.len(), wrt.len(), 0.0);
            out.hup.resize_mut(u.len(), wrt.len(), 0.0);
            for (i, cols) in chunks(wrt, chunk).enumerate().skip(1) {
                let d = stage_second_bucket(self, disc, x, u, p, lam_next, cols);
                let c0 = i * chunk;
                out.fp.columns_mut(c0, cols.len()).copy_from(&d.fp);
                out.hxp.columns_mut(c0, cols.len()).copy_from(&d.hxp);
                out.hup.columns_mut(c0, cols.len()).copy_from(&d.hup);
            }
        }
        out
    }
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs {
        let n = x.len();
        assert!(
            n < MAX_SECOND,
            "n = {n} is beyond the engine's {MAX_SECOND} directions"
        );
        let chunk = MAX_SECOND - n;
        let mut out = final_second_bucket(self, x, p, &wrt[..wrt.len().min(chunk)]);
        if wrt.len() > chunk {
            out.hxp.resize_mut(n, wrt.len(), 0.0);
            for (i, cols) in chunks(wrt, chunk).enumerate().skip(1) {
                let d = final_second_bucket(self, x, p, cols);
                out.hxp.columns_mut(i * chunk, cols.len()).copy_from(&d.hxp);
            }
        }
        out
    }
    fn stage_jacobian(
        &self,
        disc: &Discretization,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        wrt: &[usize],
    ) -> StageJacobian {
        let nm = x.len() + u.len();
        assert!(
            nm < MAX_FIRST,
            "n + m = {nm} is beyond the engine's {MAX_FIRST} directions"
        );
        let chunk = MAX_FIRST - nm;
        let mut out = stage_first_bucket(self, disc, x, u, p, &wrt[..wrt.len().min(chunk)]);
        if wrt.len() > chunk {
            out.fp.resize_mut(x.len(), wrt.len(), 0.0);
            for (i, cols) in chunks(wrt, chunk).enumerate().skip(1) {
                let d = stage_first_bucket(self, disc, x, u, p, cols);
                out.fp.columns_mut(i * chunk, cols.len()).copy_from(&d.fp);
            }
        }
        out
    }
}

/// Splits `wrt` into chunks of at most `size` parameter columns.
fn chunks(wrt: &[usize], size: usize) -> std::slice::Chunks<'_, usize> {
    wrt.chunks(size.max(1))
}

fn stage_second_bucket<M: Model>(
    model: &M,
    disc: &Discretization,
    x: &[f64],
    u: &[f64],
    p: &[f64],
    lam: &[f64],
    wrt: &[usize],
) -> StageDerivs {
    let size = x.len() + u.len() + wrt.len();
    by_bucket!(
        size,
        stage_second,
        [4, 8, 12, 16, 20, 24, 32],
        (model, disc, x, u, p, lam, wrt)
    )
}

fn final_second_bucket<M: Model>(model: &M, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs {
    let size = x.len() + wrt.len();
    by_bucket!(
        size,
        final_second,
        [4, 8, 12, 16, 20, 24, 32],
        (model, x, p, wrt)
    )
}

fn stage_first_bucket<M: Model>(
    model: &M,
    disc: &Discretization,
    x: &[f64],
    u: &[f64],
    p: &[f64],
    wrt: &[usize],
) -> StageJacobian {
    let size = x.len() + u.len() + wrt.len();
    by_bucket!(
        size,
        stage_first,
        [4, 8, 16, 32, 64],
        (model, disc, x, u, p, wrt)
    )
}

/// Seeds `values[i]` as direction `offset + i` of a second-order dual of size K.
fn seed2<const K: usize>(values: &[f64], offset: usize) -> Vec<Dual2SVec64<K>> {
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| Dual2SVec64::<K>::from_re(v).derivative(offset + i))
        .collect()
}

/// Parameters as constants, except the `wrt` ones seeded from direction `offset` on.
fn seed_params2<const K: usize>(p: &[f64], wrt: &[usize], offset: usize) -> Vec<Dual2SVec64<K>> {
    let mut out: Vec<_> = p.iter().map(|&v| Dual2SVec64::<K>::from_re(v)).collect();
    for (j, &i) in wrt.iter().enumerate() {
        out[i] = out[i].derivative(offset + j);
    }
    out
}

fn grad<const K: usize>(d: &Dual2SVec64<K>) -> [f64; K] {
    let mut g = [0.0; K];
    if let Derivative(Some(v)) = &d.v1 {
        g.copy_from_slice(v.as_slice());
    }
    g
}

fn hess<const K: usize>(d: &Dual2SVec64<K>) -> DMatrix<f64> {
    match &d.v2 {
        Derivative(Some(h)) => DMatrix::from_column_slice(K, K, h.as_slice()),
        Derivative(None) => DMatrix::zeros(K, K),
    }
}

fn stage_second<M: Model, const K: usize>(
    model: &M,
    disc: &Discretization,
    x: &[f64],
    u: &[f64],
    p: &[f64],
    lam: &[f64],
    wrt: &[usize],
) -> StageDerivs {
    let (n, m, r) = (x.len(), u.len(), wrt.len());
    let xd = seed2::<K>(x, 0);
    let ud = seed2::<K>(u, n);
    let pd = seed_params2::<K>(p, wrt, n + m);
    let f = step(model, disc, &xd, &ud, &pd);
    let c = model.stage_cost(&xd, &ud, &pd);
    let mut ham = c;
    for (fi, &li) in f.iter().zip(lam) {
        ham += *fi * li;
    }
    let mut jac = DMatrix::zeros(n, K);
    for (i, fi) in f.iter().enumerate() {
        jac.row_mut(i).copy_from_slice(&grad(fi));
    }
    let cg = grad(&c);
    let h = hess(&ham);
    StageDerivs {
        f: DVector::from_iterator(n, f.iter().map(|v| v.re)),
        cost: c.re,
        fx: jac.columns(0, n).into_owned(),
        fu: jac.columns(n, m).into_owned(),
        fp: jac.columns(n + m, r).into_owned(),
        cx: DVector::from_column_slice(&cg[..n]),
        cu: DVector::from_column_slice(&cg[n..n + m]),
        hxx: h.view((0, 0), (n, n)).into_owned(),
        hxu: h.view((0, n), (n, m)).into_owned(),
        huu: h.view((n, n), (m, m)).into_owned(),
        hxp: h.view((0, n + m), (n, r)).into_owned(),
        hup: h.view((n, n + m), (m, r)).into_owned(),
    }
}

fn final_second<M: Model, const K: usize>(
    model: &M,
    x: &[f64],
    p: &[f64],
    wrt: &[usize],
) -> FinalDerivs {
    let (n, r) = (x.len(), wrt.len());
    let xd = seed2::<K>(x, 0);
    let pd = seed_params2::<K>(p, wrt, n);
    let h = model.final_cost(&xd, &pd);
    let g = grad(&h);
    let hh = hess(&h);
    FinalDerivs {
        cost: h.re,
        hx: DVector::from_column_slice(&g[..n]),
        hxx: hh.view((0, 0), (n, n)).into_owned(),
        hxp: hh.view((0, n), (n, r)).into_owned(),
    }
}

fn stage_first<M: Model, const K: usize>(
    model: &M,
    disc: &Discretization,
    x: &[f64],
    u: &[f64],
    p: &[f64],
    wrt: &[usize],
) -> StageJacobian {
    let (n, m, r) = (x.len(), u.len(), wrt.len());
    let seed = |v: &[f64], off: usize| -> Vec<DualSVec64<K>> {
        v.iter()
            .enumerate()
            .map(|(i, &a)| DualSVec64::<K>::from_re(a).derivative(off + i))
            .collect()
    };
    let xd = seed(x, 0);
    let ud = seed(u, n);
    let mut pd: Vec<_> = p.iter().map(|&v| DualSVec64::<K>::from_re(v)).collect();
    for (j, &i) in wrt.iter().enumerate() {
        pd[i] = pd[i].derivative(n + m + j);
    }
    let f = step(model, disc, &xd, &ud, &pd);
    let c = model.stage_cost(&xd, &ud, &pd);
    let mut jac = DMatrix::zeros(n, K);
    for (i, fi) in f.iter().enumerate() {
        if let Derivative(Some(g)) = &fi.eps {
            jac.row_mut(i).copy_from_slice(g.as_slice());
        }
    }
    let mut cg = [0.0; K];
    if let Derivative(Some(g)) = &c.eps {
        cg.copy_from_slice(g.as_slice());
    }
    StageJacobian {
        f: DVector::from_iterator(n, f.iter().map(|v| v.re)),
        cost: c.re,
        cx: DVector::from_column_slice(&cg[..n]),
        cu: DVector::from_column_slice(&cg[n..n + m]),
        fx: jac.columns(0, n).into_owned(),
        fu: jac.columns(n, m).into_owned(),
        fp: jac.columns(n + m, r).into_owned(),
    }
}
