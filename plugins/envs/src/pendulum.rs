//! The inverted pendulum of the thesis's reference code: a rod on a pivot, torque input.

use oclab_oc::{Fixed, Model, ModelInfo, Scalar, Stage};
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
    type Directions = Fixed<3>;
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

#[cfg(test)]
mod tests {
    use super::*;
    use oclab_oc::{Discretization, DynModel};

    /// Largest `|E(x_k) − E(x_0)| / (m g l)` over `steps` RK4 steps of `dt` without input.
    fn drift(p: &[f64], x0: &[f64], dt: f64, steps: usize) -> f64 {
        let model = Pendulum::new();
        let disc = Discretization::rk4(dt);
        let e0 = Pendulum::energy(x0, p);
        let mut x = x0.to_vec();
        let mut worst = 0.0_f64;
        for _ in 0..steps {
            x = model
                .step(&disc, Stage::default(), &x, &[0.0], p)
                .as_slice()
                .to_vec();
            worst = worst.max((Pendulum::energy(&x, p) - e0).abs());
        }
        worst / (p[1] * p[6] * p[0])
    }

    #[test]
    fn undamped_pendulum_conserves_energy_under_rk4() {
        let mut p = Pendulum::DEFAULTS;
        p[2] = 0.0;
        // A large swing (amplitude ≈ 2.6 rad, period ≈ 3.4 s): 10 s with dt = 0.01.
        let x0 = [2.0, 3.0];
        let coarse = drift(&p, &x0, 0.01, 1000);
        let fine = drift(&p, &x0, 0.005, 2000);
        eprintln!(
            "pendulum energy drift / (m g l) over 10 s: dt 0.01 {coarse:.2e}, dt 0.005 {fine:.2e}, ratio {:.1}",
            coarse / fine
        );
        // Measured 3.5e-7 (dt 0.01) and 1.3e-8 (dt 0.005).
        assert!(coarse < 1e-6, "drift {coarse:e}");
        // Integrator accuracy, not a modelling error: RK4's error is at least fourth order, so
        // halving dt divides the drift by 16 or more (a modelling error would not shrink).
        assert!(coarse / fine > 12.0, "ratio {}", coarse / fine);
        // And E really is the model's: with damping it decreases, at rate −d q̇².
        let mut damped = p;
        damped[2] = 0.1;
        let mut dx = [0.0; 2];
        Model::dynamics(
            &Pendulum::new(),
            Stage::default(),
            &x0,
            &[0.0],
            &damped,
            &mut dx,
        );
        let de = damped[1] * damped[0].powi(2) / 3.0 * x0[1] * dx[1]
            + damped[1] * damped[6] * damped[0] * x0[0].sin() * dx[0];
        assert!((de + damped[2] * x0[1] * x0[1]).abs() < 1e-12, "dE/dt {de}");
    }
}
