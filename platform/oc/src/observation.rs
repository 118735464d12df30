//! Observation maps `y = g(x, θ)` (what sparse demonstrations record), written once over the
//! engine's scalar so their Jacobians are exact.

use crate::model::Scalar;
use nalgebra::{DMatrix, DVector};
use num_dual::{Derivative, DualSVec64};

/// An observation of the state, generic over [`Scalar`].
pub trait Observation: Send + Sync {
    /// Names of the observed quantities (length of `y`).
    fn names(&self) -> Vec<String>;
    /// `y = g(x, θ)`.
    fn observe<D: Scalar>(&self, x: &[D], p: &[D]) -> Vec<D>;
}

/// An observation with its Jacobians.
#[derive(Clone, Debug)]
pub struct ObservationJacobian {
    /// `y`.
    pub y: DVector<f64>,
    /// `∂g/∂x`.
    pub gx: DMatrix<f64>,
    /// `∂g/∂θ` (all parameters).
    pub gp: DMatrix<f64>,
}

/// Object-safe face of an [`Observation`].
pub trait DynObservation: Send + Sync {
    /// Names of the observed quantities.
    fn names(&self) -> Vec<String>;
    /// `y = g(x, θ)`.
    fn observe(&self, x: &[f64], p: &[f64]) -> DVector<f64>;
    /// `y` with `∂g/∂x` and `∂g/∂θ`.
    fn jacobian(&self, x: &[f64], p: &[f64]) -> ObservationJacobian;
}

impl<O: Observation> DynObservation for O {
    fn names(&self) -> Vec<String> {
        Observation::names(self)
    }
    fn observe(&self, x: &[f64], p: &[f64]) -> DVector<f64> {
        DVector::from_vec(Observation::observe(self, x, p))
    }
    fn jacobian(&self, x: &[f64], p: &[f64]) -> ObservationJacobian {
        let size = x.len() + p.len();
        macro_rules! go {
            ($($k:literal),*) => {{
                $( if size <= $k { return jacobian_static::<O, $k>(self, x, p); } )*
                panic!("observation over {size} variables exceeds 64 directions")
            }};
        }
        go!(8, 16, 32, 64)
    }
}

fn jacobian_static<O: Observation, const K: usize>(
    obs: &O,
    x: &[f64],
    p: &[f64],
) -> ObservationJacobian {
    let n = x.len();
    let seed = |v: &[f64], off: usize| -> Vec<DualSVec64<K>> {
        v.iter()
            .enumerate()
            .map(|(i, &a)| DualSVec64::<K>::from_re(a).derivative(off + i))
            .collect()
    };
    let y = obs.observe(&seed(x, 0), &seed(p, n));
    let mut jac = DMatrix::zeros(y.len(), K);
    for (i, yi) in y.iter().enumerate() {
        if let Derivative(Some(g)) = &yi.eps {
            jac.row_mut(i).copy_from_slice(g.as_slice());
        }
    }
    ObservationJacobian {
        y: DVector::from_iterator(y.len(), y.iter().map(|v| v.re)),
        gx: jac.columns(0, n).into_owned(),
        gp: jac.columns(n, p.len()).into_owned(),
    }
}
