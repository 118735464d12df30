//! The cart-pole of the thesis's reference code (pole angle 0 hanging down, goal upright).

use oclab_oc::{Model, ModelInfo, Scalar, Stage};
use std::f64::consts::PI;

/// Cart on a rail with a pole on a pivot; force on the cart. Cost
/// `w_x x² + w_q (q − π)² + w_dx ẋ² + w_dq q̇² + w_u u²`, final cost without `u`.
pub struct CartPole {
    info: ModelInfo,
}

impl CartPole {
    /// Parameter names, in θ order.
    pub const PARAMS: [&'static str; 9] = ["mc", "mp", "l", "wx", "wq", "wdx", "wdq", "wu", "g"];
    /// Reference values of [`Self::PARAMS`] (the imitation-learning setting).
    pub const DEFAULTS: [f64; 9] = [0.5, 0.5, 1.0, 1.0, 6.0, 1.0, 1.0, 0.1, 10.0];

    /// The model with the reference variable names.
    pub fn new() -> Self {
        Self {
            info: ModelInfo::new(&["x", "q", "dx", "dq"], &["u"], &Self::PARAMS),
        }
    }
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl Model for CartPole {
    const DIRECTIONS: Option<usize> = Some(5);
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        let (mc, mp, l, g) = (p[0], p[1], p[2], p[8]);
        let (q, dq) = (x[1], x[3]);
        let (s, c) = (q.sin(), q.cos());
        let den = mc + mp * s * s;
        dxdt[0] = x[2];
        dxdt[1] = dq;
        dxdt[2] = (u[0] + mp * s * (l * dq * dq + g * c)) / den;
        dxdt[3] = (-u[0] * c - mp * l * dq * dq * c * s - (mc + mp) * g * s) / (l * den);
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        self.final_cost(x, p) + p[7] * u[0] * u[0]
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        let dq = x[1] - PI;
        p[3] * x[0] * x[0] + p[4] * dq * dq + p[5] * x[2] * x[2] + p[6] * x[3] * x[3]
    }
}

impl CartPole {
    /// Mechanical energy consistent with the model's equations (a point-mass pole of mass
    /// `mp` at distance `l` from the pivot, at `[x + l sin q, −l cos q]`):
    /// `E = ½(mc + mp)ẋ² + mp l ẋ q̇ cos q + ½ mp l² q̇² − mp g l cos q`, so `dE/dt = u ẋ`;
    /// conserved with `u = 0`.
    pub fn energy(x: &[f64], p: &[f64]) -> f64 {
        let (mc, mp, l, g) = (p[0], p[1], p[2], p[8]);
        let (q, dx, dq) = (x[1], x[2], x[3]);
        0.5 * (mc + mp) * dx * dx + mp * l * dx * dq * q.cos() + 0.5 * mp * l * l * dq * dq
            - mp * g * l * q.cos()
    }
}
