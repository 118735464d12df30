//! Parameterized control laws `u_t = π(t, x_t, θ)` for the control/planning mode.

use crate::model::Scalar;
use nalgebra::{DMatrix, DVector};
use num_dual::{Derivative, DualSVec64};

/// A control law written once, generic over [`Scalar`] so its Jacobians are exact.
pub trait Policy: Send + Sync {
    /// State dimension it reads.
    fn state_dim(&self) -> usize;
    /// Control dimension it writes.
    fn control_dim(&self) -> usize;
    /// Number of policy parameters.
    fn param_count(&self) -> usize;
    /// Writes `u = π(t, x, θ)` into `u` (length m).
    fn control<D: Scalar>(&self, t: usize, x: &[D], theta: &[D], u: &mut [D]);
    /// `π` with its Jacobians in closed form, for a policy that has a cheaper way to them than
    /// forward duals over all `n + r` directions (a network's backpropagation: one backward
    /// sweep per control). `None`, the default: [`DynPolicy::jacobian`] differentiates
    /// [`Policy::control`] with duals.
    fn closed_form_jacobian(
        &self,
        _t: usize,
        _x: &[f64],
        _theta: &[f64],
    ) -> Option<PolicyJacobian> {
        None
    }
}

/// A control value with its Jacobians.
#[derive(Clone, Debug)]
pub struct PolicyJacobian {
    /// `π(t, x, θ)`.
    pub u: DVector<f64>,
    /// `∂π/∂x` (m×n).
    pub ux: DMatrix<f64>,
    /// `∂π/∂θ` (m×r).
    pub up: DMatrix<f64>,
}

/// Object-safe face of a [`Policy`].
pub trait DynPolicy: Send + Sync {
    /// State dimension.
    fn state_dim(&self) -> usize;
    /// Control dimension.
    fn control_dim(&self) -> usize;
    /// Number of parameters.
    fn param_count(&self) -> usize;
    /// `π(t, x, θ)`.
    fn control(&self, t: usize, x: &[f64], theta: &[f64]) -> DVector<f64>;
    /// `π` with its Jacobians: [`Policy::closed_form_jacobian`] where the policy has one, else
    /// by forward duals through [`Policy::control`].
    fn jacobian(&self, t: usize, x: &[f64], theta: &[f64]) -> PolicyJacobian;
}

/// Largest number of first-order directions per evaluation; more parameters go in chunks.
const MAX_DIRECTIONS: usize = 128;

impl<P: Policy> DynPolicy for P {
    fn state_dim(&self) -> usize {
        Policy::state_dim(self)
    }
    fn control_dim(&self) -> usize {
        Policy::control_dim(self)
    }
    fn param_count(&self) -> usize {
        Policy::param_count(self)
    }
    fn control(&self, t: usize, x: &[f64], theta: &[f64]) -> DVector<f64> {
        let mut u = vec![0.0; Policy::control_dim(self)];
        Policy::control(self, t, x, theta, &mut u);
        DVector::from_vec(u)
    }
    fn jacobian(&self, t: usize, x: &[f64], theta: &[f64]) -> PolicyJacobian {
        if let Some(j) = Policy::closed_form_jacobian(self, t, x, theta) {
            return j;
        }
        let n = x.len();
        assert!(n < MAX_DIRECTIONS, "policy state dimension {n} too large");
        let chunk = MAX_DIRECTIONS - n;
        let cols: Vec<usize> = (0..theta.len()).collect();
        let first = &cols[..cols.len().min(chunk)];
        let mut out = jacobian_bucket(self, t, x, theta, first);
        if cols.len() > chunk {
            out.up.resize_mut(out.u.len(), cols.len(), 0.0);
            for (i, part) in cols.chunks(chunk).enumerate().skip(1) {
                let d = jacobian_bucket(self, t, x, theta, part);
                out.up.columns_mut(i * chunk, part.len()).copy_from(&d.up);
            }
        }
        out
    }
}

fn jacobian_bucket<P: Policy>(
    p: &P,
    t: usize,
    x: &[f64],
    th: &[f64],
    wrt: &[usize],
) -> PolicyJacobian {
    let size = x.len() + wrt.len();
    macro_rules! go {
        ($($k:literal),*) => {{
            $( if size <= $k { return jacobian_static::<P, $k>(p, t, x, th, wrt); } )*
            unreachable!()
        }};
    }
    go!(4, 8, 16, 32, 64, 128)
}

fn jacobian_static<P: Policy, const K: usize>(
    policy: &P,
    t: usize,
    x: &[f64],
    theta: &[f64],
    wrt: &[usize],
) -> PolicyJacobian {
    let n = x.len();
    let m = Policy::control_dim(policy);
    let xd: Vec<_> = x
        .iter()
        .enumerate()
        .map(|(i, &v)| DualSVec64::<K>::from_re(v).derivative(i))
        .collect();
    let mut pd: Vec<_> = theta.iter().map(|&v| DualSVec64::<K>::from_re(v)).collect();
    for (j, &i) in wrt.iter().enumerate() {
        pd[i] = pd[i].derivative(n + j);
    }
    let mut u = vec![DualSVec64::<K>::from_re(0.0); m];
    policy.control(t, &xd, &pd, &mut u);
    let mut jac = DMatrix::zeros(m, K);
    for (i, ui) in u.iter().enumerate() {
        if let Derivative(Some(g)) = &ui.eps {
            jac.row_mut(i).copy_from_slice(g.as_slice());
        }
    }
    PolicyJacobian {
        u: DVector::from_iterator(m, u.iter().map(|v| v.re)),
        ux: jac.columns(0, n).into_owned(),
        up: jac.columns(n, wrt.len()).into_owned(),
    }
}
