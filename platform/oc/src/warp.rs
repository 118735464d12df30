//! Time warping (thesis ch. 4): a model re-timed onto a demonstration's time axis τ by a
//! polynomial warp `t = w_β(τ) = Σ_{i=1}^{s} β_i τ^i`, and integrated over each step the way
//! the thesis's code does (RK4 sub-steps with the control held, the running cost integrated
//! along them).

use crate::model::{Model, ModelInfo, Scalar, Stage};

/// The polynomial time warp `t = w_β(τ) = Σ_{i=1}^{s} β_i τ^i` (thesis eq. 4.9): `w(0) = 0`, and
/// it is a warp when its rate `v_β(τ) = Σ i β_i τ^{i−1}` is positive on the horizon (eq. 4.8).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimeWarp {
    /// The degree s ≥ 1 (1: the linear warp `t = β₁τ` of most experiments).
    pub degree: usize,
}

impl TimeWarp {
    /// The names of the coefficients, `beta1 … beta<s>`.
    pub fn names(self) -> Vec<String> {
        (1..=self.degree).map(|i| format!("beta{i}")).collect()
    }
    /// Robot time `w_β(τ)`.
    pub fn time(self, tau: f64, beta: &[f64]) -> f64 {
        beta.iter()
            .take(self.degree)
            .enumerate()
            .map(|(i, b)| b * tau.powi(i as i32 + 1))
            .sum()
    }
    /// The rate `v_β(τ) = dw/dτ`, generic over the scalar (β may be dual numbers).
    pub fn rate<D: Scalar>(self, tau: f64, beta: &[D]) -> D {
        let mut v = D::from(0.0);
        for (i, &b) in beta.iter().take(self.degree).enumerate() {
            v += b * ((i + 1) as f64 * tau.powi(i as i32));
        }
        v
    }
    /// The smallest rate on `[0, horizon]` and where it is, from the polynomial's values at the
    /// ends and at the real roots of its derivative (exact for s ≤ 3; s = 4 adds a fine grid).
    pub fn slowest(self, beta: &[f64], horizon: f64) -> (f64, f64) {
        let mut candidates = vec![0.0, horizon];
        match self.degree {
            0..=2 => {}
            3 => {
                // v' = 2β₂ + 6β₃τ.
                if beta[2] != 0.0 {
                    candidates.push(-beta[1] / (3.0 * beta[2]));
                }
            }
            _ => candidates.extend((1..1000).map(|k| horizon * k as f64 / 1000.0)),
        }
        candidates
            .into_iter()
            .filter(|t| (0.0..=horizon).contains(t))
            .map(|t| (self.rate(t, beta), t))
            .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a })
    }
}

/// A model on the demonstration's time axis τ: `dx/dτ = v_β(τ) f(x, u)`, running cost
/// `v_β(τ) c(x, u)`, final cost unchanged (thesis eq. 4.12), θ = (the model's, β).
///
/// Each step of length `dt` (from [`Stage::dt`]) is `substeps` RK4 steps with the control held,
/// and its stage cost is the running cost integrated along the same RK4 steps: the
/// discretization of the thesis's code (piecewise-constant control, RK4 × 4 per interval),
/// which its Table 4.1 needs to three decimals (spec §2.7). The wrapped model sees stages on
/// the τ axis.
pub struct Warped<M> {
    inner: M,
    warp: TimeWarp,
    substeps: usize,
    info: ModelInfo,
}

impl<M: Model> Warped<M> {
    /// `inner` re-timed by `warp`, each step integrated by `substeps` (≥ 1) RK4 steps.
    pub fn new(inner: M, warp: TimeWarp, substeps: usize) -> Self {
        let mut params = inner.info().params.clone();
        params.extend(warp.names());
        let info = inner.info().with_params(params);
        Self {
            inner,
            warp,
            substeps: substeps.max(1),
            info,
        }
    }

    /// The end of one step from `x` under `u`, and (with `cost`) the integrated running cost.
    fn integrate<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D], cost: bool) -> (Vec<D>, D) {
        let r = self.inner.info().r();
        let (inner_p, beta) = p.split_at(r);
        let n = x.len();
        let zero = D::from(0.0);
        let h = s.dt / self.substeps as f64;
        let mut x = x.to_vec();
        let mut total = zero;
        let mut k = [vec![zero; n], vec![zero; n], vec![zero; n], vec![zero; n]];
        let mut c = [zero; 4];
        let mut tmp = vec![zero; n];
        for j in 0..self.substeps {
            let tau = s.time + j as f64 * h;
            for (stage, offset) in [0.0, 0.5, 0.5, 1.0].into_iter().enumerate() {
                let from = match stage {
                    0 => None,
                    1 | 2 => Some((0.5 * h, stage - 1)),
                    _ => Some((h, 2)),
                };
                match from {
                    None => tmp.copy_from_slice(&x),
                    Some((a, prev)) => {
                        for i in 0..n {
                            tmp[i] = x[i] + k[prev][i] * a;
                        }
                    }
                }
                let at = Stage {
                    index: s.index,
                    time: tau + offset * h,
                    dt: h,
                };
                let v = self.warp.rate(at.time, beta);
                k[stage].fill(zero);
                inner_dynamics(&self.inner, at, &tmp, u, inner_p, &mut k[stage]);
                for ki in k[stage].iter_mut() {
                    *ki *= v;
                }
                if cost {
                    c[stage] = v * inner_cost(&self.inner, at, &tmp, u, inner_p);
                }
            }
            for i in 0..n {
                x[i] += (k[0][i] + k[1][i] * 2.0 + k[2][i] * 2.0 + k[3][i]) * (h / 6.0);
            }
            if cost {
                total += (c[0] + c[1] * 2.0 + c[2] * 2.0 + c[3]) * (h / 6.0);
            }
        }
        (x, total)
    }
}

// The wrapped model's functions are called, not inlined, in the sub-step loop: every
// environment × cost family has a warped variant, and inlining each one's dual-number code
// into it again grew `oclab-envs`'s compile time by three quarters.
#[inline(never)]
fn inner_dynamics<M: Model, D: Scalar>(m: &M, s: Stage, x: &[D], u: &[D], p: &[D], out: &mut [D]) {
    m.dynamics(s, x, u, p, out)
}

#[inline(never)]
fn inner_cost<M: Model, D: Scalar>(m: &M, s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
    m.stage_cost(s, x, u, p)
}

impl<M: Model> Model for Warped<M> {
    const DIRECTIONS: Option<usize> = M::DIRECTIONS;
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        let (inner_p, beta) = p.split_at(self.inner.info().r());
        self.inner.dynamics(s, x, u, inner_p, dxdt);
        let v = self.warp.rate(s.time, beta);
        for d in dxdt.iter_mut() {
            *d *= v;
        }
    }
    fn stage_cost<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        self.integrate(s, x, u, p, true).1
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        self.inner.final_cost(x, &p[..self.inner.info().r()])
    }
    fn discrete_step<D: Scalar>(
        &self,
        s: Stage,
        x: &[D],
        u: &[D],
        p: &[D],
        next: &mut [D],
    ) -> bool {
        next.copy_from_slice(&self.integrate(s, x, u, p, false).0);
        true
    }
}
