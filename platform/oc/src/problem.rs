//! A finite-horizon optimal-control problem and the trajectories it produces.

use crate::derivs::DynModel;
use crate::discretize::Discretization;
use crate::error::{OcError, OcResult};
use nalgebra::DVector;

/// Box bounds `lower ≤ u_t ≤ upper` on every control.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlBounds {
    /// Lower bounds (length m; `-inf` for none).
    pub lower: DVector<f64>,
    /// Upper bounds (length m; `inf` for none).
    pub upper: DVector<f64>,
}

impl ControlBounds {
    /// Clamps `u` into the box.
    pub fn clamp(&self, u: &DVector<f64>) -> DVector<f64> {
        u.zip_zip_map(&self.lower, &self.upper, |v, lo, hi| v.clamp(lo, hi))
    }
}

/// `min Σ c(x_t,u_t,θ) + h(x_T,θ)` subject to `x_{t+1} = f(x_t,u_t,θ)`, `x_0` given.
#[derive(Clone)]
pub struct Problem<'a> {
    /// The system.
    pub model: &'a dyn DynModel,
    /// Step length and integration rule.
    pub disc: Discretization,
    /// Parameter vector θ (length r).
    pub params: Vec<f64>,
    /// Initial state (length n).
    pub x0: DVector<f64>,
    /// Number of control steps T.
    pub horizon: usize,
    /// Optional box bounds on the controls.
    pub bounds: Option<ControlBounds>,
}

impl<'a> Problem<'a> {
    /// Checks dimensions and domains and builds the problem.
    pub fn new(
        model: &'a dyn DynModel,
        disc: Discretization,
        params: Vec<f64>,
        x0: Vec<f64>,
        horizon: usize,
    ) -> OcResult<Self> {
        let info = model.info();
        check_len("initial state x0", x0.len(), info.n())?;
        check_len("parameter vector", params.len(), info.r())?;
        if horizon == 0 {
            return Err(invalid("horizon", "must be at least 1 step"));
        }
        if !(disc.dt.is_finite() && disc.dt > 0.0) {
            return Err(invalid(
                "dt",
                &format!("must be a positive number, got {}", disc.dt),
            ));
        }
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return Err(invalid(
                "initial state x0",
                &format!("entry {i} is not finite"),
            ));
        }
        if let Some(i) = params.iter().position(|v| !v.is_finite()) {
            return Err(invalid(
                "parameters",
                &format!("`{}` is not finite", info.params[i]),
            ));
        }
        Ok(Self {
            model,
            disc,
            params,
            x0: DVector::from_vec(x0),
            horizon,
            bounds: None,
        })
    }

    /// Adds control bounds (checked: right length, lower ≤ upper).
    pub fn with_bounds(mut self, lower: Vec<f64>, upper: Vec<f64>) -> OcResult<Self> {
        let m = self.model.info().m();
        check_len("lower control bound", lower.len(), m)?;
        check_len("upper control bound", upper.len(), m)?;
        if lower
            .iter()
            .zip(&upper)
            .any(|(lo, hi)| lo.partial_cmp(hi).is_none_or(|o| o.is_gt()))
        {
            return Err(invalid(
                "control bounds",
                "every lower bound must be ≤ its upper bound",
            ));
        }
        self.bounds = Some(ControlBounds {
            lower: DVector::from_vec(lower),
            upper: DVector::from_vec(upper),
        });
        Ok(self)
    }

    /// Rolls the dynamics forward from `x0` under `controls` (length T, each length m).
    pub fn rollout(&self, controls: &[DVector<f64>]) -> OcResult<Trajectory> {
        check_len("control sequence", controls.len(), self.horizon)?;
        let m = self.model.info().m();
        let mut x = Vec::with_capacity(self.horizon + 1);
        x.push(self.x0.clone());
        for (t, u) in controls.iter().enumerate() {
            check_len("control", u.len(), m)?;
            let s = self.disc.stage(t);
            let next = self
                .model
                .step(&self.disc, s, x[t].as_slice(), u.as_slice(), &self.params);
            if next.iter().any(|v| !v.is_finite()) {
                return Err(OcError::NonFinite {
                    what: "state".into(),
                    step: t + 1,
                });
            }
            x.push(next);
        }
        Ok(Trajectory {
            x,
            u: controls.to_vec(),
        })
    }

    /// Total cost `Σ c + h` of a trajectory.
    pub fn cost(&self, traj: &Trajectory) -> f64 {
        let p = &self.params;
        let running: f64 = (0..self.horizon)
            .map(|t| {
                let s = self.disc.stage(t);
                self.model
                    .stage_cost(s, traj.x[t].as_slice(), traj.u[t].as_slice(), p)
            })
            .sum();
        running + self.model.final_cost(traj.x[self.horizon].as_slice(), p)
    }

    /// `horizon` zero controls.
    pub fn zero_controls(&self) -> Vec<DVector<f64>> {
        vec![DVector::zeros(self.model.info().m()); self.horizon]
    }
}

/// States `x_0..x_T` and controls `u_0..u_{T-1}`.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// T+1 states.
    pub x: Vec<DVector<f64>>,
    /// T controls.
    pub u: Vec<DVector<f64>>,
}

impl Trajectory {
    /// Number of control steps T.
    pub fn horizon(&self) -> usize {
        self.u.len()
    }
}

pub(crate) fn check_len(what: &str, got: usize, expected: usize) -> OcResult<()> {
    if got == expected {
        Ok(())
    } else {
        Err(OcError::Dimension {
            what: what.into(),
            got,
            expected,
        })
    }
}

pub(crate) fn invalid(what: &str, reason: &str) -> OcError {
    OcError::Invalid {
        what: what.into(),
        reason: reason.into(),
    }
}
