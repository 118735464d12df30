//! Turning continuous dynamics into the discrete map `x⁺ = f(x, u, θ)` the solvers work with.

use crate::model::{Model, Scalar, Stage};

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
    /// The start of stage `t`.
    pub fn stage(&self, t: usize) -> Stage {
        Stage::start(t, self.dt)
    }
}

/// One discrete step of `model` from stage `s`, generic over the scalar so derivatives flow
/// through it.
pub fn step<M: Model + ?Sized, D: Scalar>(
    model: &M,
    disc: &Discretization,
    s: Stage,
    x: &[D],
    u: &[D],
    p: &[D],
) -> Vec<D> {
    let n = x.len();
    let zero = D::from(0.0);
    let mut out = vec![zero; n];
    let mut scratch = match disc.integrator {
        Integrator::Euler => Vec::new(),
        Integrator::Rk4 => vec![zero; 4 * n],
    };
    step_into(model, disc, s, x, u, p, &mut out, &mut scratch);
    out
}

/// [`step`] without allocating: writes `x⁺` into `out` (length n). `scratch` must hold at least
/// `4n` values for RK4 (Euler does not use it).
#[allow(clippy::too_many_arguments)]
pub fn step_into<M: Model + ?Sized, D: Scalar>(
    model: &M,
    disc: &Discretization,
    s: Stage,
    x: &[D],
    u: &[D],
    p: &[D],
    out: &mut [D],
    scratch: &mut [D],
) {
    let n = x.len();
    let dt = D::from(disc.dt);
    let zero = D::from(0.0);
    out.fill(zero);
    if model.discrete_step(s, x, u, p, out) {
        return;
    }
    match disc.integrator {
        Integrator::Euler => {
            model.dynamics(s, x, u, p, out);
            for (o, &xi) in out.iter_mut().zip(x) {
                *o = xi + dt * *o;
            }
        }
        Integrator::Rk4 => {
            let half = dt * 0.5;
            let (k1, rest) = scratch[..4 * n].split_at_mut(n);
            let (k2, rest) = rest.split_at_mut(n);
            let (k3, tmp) = rest.split_at_mut(n);
            for k in [&mut *k1, &mut *k2, &mut *k3] {
                k.fill(zero);
            }
            let mid = Stage {
                time: s.time + 0.5 * disc.dt,
                ..s
            };
            let end = Stage {
                time: s.time + disc.dt,
                ..s
            };
            model.dynamics(s, x, u, p, k1);
            for i in 0..n {
                tmp[i] = x[i] + half * k1[i];
            }
            model.dynamics(mid, tmp, u, p, k2);
            for i in 0..n {
                tmp[i] = x[i] + half * k2[i];
            }
            model.dynamics(mid, tmp, u, p, k3);
            for i in 0..n {
                tmp[i] = x[i] + dt * k3[i];
            }
            model.dynamics(end, tmp, u, p, out);
            for i in 0..n {
                out[i] = x[i] + dt / 6.0 * (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + out[i]);
            }
        }
    }
}
