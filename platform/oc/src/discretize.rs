//! Turning continuous dynamics into the discrete map `x⁺ = f(x, u, θ)` the solvers work with.

use crate::model::{Model, Scalar};

/// The integration rule of one time step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Integrator {
    /// `x⁺ = x + dt·ẋ` — what the thesis and its reference code use.
    #[default]
    Euler,
    /// Classical fourth-order Runge–Kutta.
    Rk4,
}

impl Integrator {
    /// Parses `euler` or `rk4`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "euler" => Some(Self::Euler),
            "rk4" => Some(Self::Rk4),
            _ => None,
        }
    }
    /// The manifest name of the rule.
    pub fn name(self) -> &'static str {
        match self {
            Self::Euler => "euler",
            Self::Rk4 => "rk4",
        }
    }
}

/// Time step and rule: together with a [`Model`] they define the discrete system.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Discretization {
    /// Step length in seconds.
    pub dt: f64,
    /// Integration rule.
    pub integrator: Integrator,
}

impl Discretization {
    /// Euler steps of length `dt`.
    pub fn euler(dt: f64) -> Self {
        Self {
            dt,
            integrator: Integrator::Euler,
        }
    }
    /// RK4 steps of length `dt`.
    pub fn rk4(dt: f64) -> Self {
        Self {
            dt,
            integrator: Integrator::Rk4,
        }
    }
}

/// One discrete step of `model`, generic over the scalar so derivatives flow through it.
pub fn step<M: Model + ?Sized, D: Scalar>(
    model: &M,
    disc: &Discretization,
    x: &[D],
    u: &[D],
    p: &[D],
) -> Vec<D> {
    let n = x.len();
    let dt = D::from(disc.dt);
    let zero = D::from(0.0);
    let mut k1 = vec![zero; n];
    model.dynamics(x, u, p, &mut k1);
    match disc.integrator {
        Integrator::Euler => x.iter().zip(&k1).map(|(&xi, &ki)| xi + dt * ki).collect(),
        Integrator::Rk4 => {
            let half = dt * 0.5;
            let shifted = |k: &[D], h: D| -> Vec<D> {
                x.iter().zip(k).map(|(&xi, &ki)| xi + h * ki).collect()
            };
            let mut k2 = vec![zero; n];
            model.dynamics(&shifted(&k1, half), u, p, &mut k2);
            let mut k3 = vec![zero; n];
            model.dynamics(&shifted(&k2, half), u, p, &mut k3);
            let mut k4 = vec![zero; n];
            model.dynamics(&shifted(&k3, dt), u, p, &mut k4);
            (0..n)
                .map(|i| x[i] + dt / 6.0 * (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]))
                .collect()
        }
    }
}
