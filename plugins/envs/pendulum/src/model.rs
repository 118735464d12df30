//! The inverted pendulum of the thesis's reference code: a rod on a pivot, torque input.

use oclab_oc::{Model, ModelInfo, Scalar, Stage};
use std::f64::consts::PI;

/// `q̈ = (u − m g l sin q − d q̇) / (m l² / 3)`, q measured from hanging down; cost
/// `w_q (q − π)² + w_dq q̇² + w_u u²`, final cost without the `u` term.
pub struct Pendulum {
    info: ModelInfo,
}

impl Pendulum {
    /// Parameter names, in θ order.
    pub const PARAMS: [&'static str; 7] = ["l", "m", "damping", "wq", "wdq", "wu", "g"];
    /// Reference values of [`Self::PARAMS`].
    pub const DEFAULTS: [f64; 7] = [1.0, 1.0, 0.1, 10.0, 1.0, 0.001, 10.0];

    /// The model with the reference variable names.
    pub fn new() -> Self {
        Self {
            info: ModelInfo::new(&["q", "dq"], &["u"], &Self::PARAMS),
        }
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Model for Pendulum {
    const DIRECTIONS: Option<usize> = Some(3);
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        let (l, m, d, g) = (p[0], p[1], p[2], p[6]);
        let inertia = m * l * l / 3.0;
        dxdt[0] = x[1];
        dxdt[1] = (u[0] - m * g * l * x[0].sin() - d * x[1]) / inertia;
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        self.final_cost(x, p) + p[5] * u[0] * u[0]
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        let dq = x[0] - PI;
        p[3] * dq * dq + p[4] * x[1] * x[1]
    }
}

impl Pendulum {
    /// Mechanical energy consistent with the model's equation:
    /// `E = ½ (m l²/3) q̇² − m g l cos q` (the REF's rod inertia with its gravity torque
    /// `m g l sin q`, so `dE/dt = (u − d q̇) q̇`); conserved with `u = 0` and no damping.
    pub fn energy(x: &[f64], p: &[f64]) -> f64 {
        let (l, m, g) = (p[0], p[1], p[6]);
        0.5 * m * l * l / 3.0 * x[1] * x[1] - m * g * l * x[0].cos()
    }
}
