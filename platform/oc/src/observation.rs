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
        // Dual directions: the n states, then the parameters in chunks that fit the largest
        // bucket (a neural objective has hundreds of parameters).
        let n = x.len();
        assert!(n < 64, "observation of {n} states exceeds 64 directions");
        let chunk = 64 - n;
        let mut out: Option<ObservationJacobian> = None;
        let mut start = 0;
        loop {
            let cols = start..(start + chunk).min(p.len());
            let size = n + cols.len();
            macro_rules! go {
                ($($k:literal),*) => {{
                    $( if size <= $k { jacobian_static::<O, $k>(self, x, p, cols.clone()) } else )*
                    { unreachable!("at most 64 directions") }
                }};
            }
            let part = go!(8, 16, 32, 64);
            match &mut out {
                None => {
                    let mut first = part;
                    first.gp = first.gp.resize_horizontally(p.len(), 0.0);
                    out = Some(first);
                }
                Some(o) => o.gp.columns_mut(cols.start, cols.len()).copy_from(&part.gp),
            }
            start = cols.end;
            if start >= p.len() {
                return out.expect("one pass at least");
            }
        }
    }
}

/// `y`, `∂g/∂x` and the columns `cols` of `∂g/∂θ` (in `gp`, `cols.len()` wide) in one pass.
fn jacobian_static<O: Observation, const K: usize>(
    obs: &O,
    x: &[f64],
    p: &[f64],
    cols: std::ops::Range<usize>,
) -> ObservationJacobian {
    let n = x.len();
    let xd: Vec<DualSVec64<K>> = x
        .iter()
        .enumerate()
        .map(|(i, &a)| DualSVec64::<K>::from_re(a).derivative(i))
        .collect();
    let pd: Vec<DualSVec64<K>> = p
        .iter()
        .enumerate()
        .map(|(i, &a)| {
            let d = DualSVec64::<K>::from_re(a);
            if cols.contains(&i) {
                d.derivative(n + i - cols.start)
            } else {
                d
            }
        })
        .collect();
    let y = obs.observe(&xd, &pd);
    let mut jac = DMatrix::zeros(y.len(), K);
    for (i, yi) in y.iter().enumerate() {
        if let Derivative(Some(g)) = &yi.eps {
            jac.row_mut(i).copy_from_slice(g.as_slice());
        }
    }
    ObservationJacobian {
        y: DVector::from_iterator(y.len(), y.iter().map(|v| v.re)),
        gx: jac.columns(0, n).into_owned(),
        gp: jac.columns(n, cols.len()).into_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `y = (Σ_i p_i·i·x_0, x_1²)`: every parameter column is known.
    struct Weighted;

    impl Observation for Weighted {
        fn names(&self) -> Vec<String> {
            vec!["weighted".into(), "square".into()]
        }
        fn observe<D: Scalar>(&self, x: &[D], p: &[D]) -> Vec<D> {
            let s = p
                .iter()
                .enumerate()
                .fold(D::from(0.0), |s, (i, &v)| s + v * (i as f64));
            vec![s * x[0], x[1] * x[1]]
        }
    }

    #[test]
    fn jacobians_over_more_parameters_than_one_pass_holds_are_exact() {
        for r in [0, 3, 62, 63, 200] {
            let x = [0.7, -1.3];
            let p: Vec<f64> = (0..r).map(|i| 0.01 * i as f64).collect();
            let j = DynObservation::jacobian(&Weighted, &x, &p);
            assert_eq!(j.gp.shape(), (2, r));
            let s: f64 = p.iter().enumerate().map(|(i, v)| v * i as f64).sum();
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
            assert!(close(j.y[0], s * 0.7) && close(j.y[1], 1.69), "{}", j.y);
            assert!(
                close(j.gx[(0, 0)], s) && close(j.gx[(1, 1)], -2.6),
                "{}",
                j.gx
            );
            for i in 0..r {
                assert!(close(j.gp[(0, i)], i as f64 * 0.7), "column {i} of {r}");
                assert_eq!(j.gp[(1, i)], 0.0);
            }
        }
    }
}
