//! The cart-pole of the thesis's reference code (pole angle 0 hanging down, goal upright).

use oclab_oc::{Fixed, Model, ModelInfo, Scalar, Stage};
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
    type Directions = Fixed<5>;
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

#[cfg(test)]
mod tests {
    use super::*;
    use oclab_oc::{Discretization, DynModel};

    /// Largest `|E(x_k) − E(x_0)| / (mp g l)` over `steps` RK4 steps of `dt` without input.
    fn drift(p: &[f64], x0: &[f64], dt: f64, steps: usize) -> f64 {
        let model = CartPole::new();
        let disc = Discretization::rk4(dt);
        let e0 = CartPole::energy(x0, p);
        let mut x = x0.to_vec();
        let mut worst = 0.0_f64;
        for _ in 0..steps {
            x = model
                .step(&disc, Stage::default(), &x, &[0.0], p)
                .as_slice()
                .to_vec();
            worst = worst.max((CartPole::energy(&x, p) - e0).abs());
        }
        worst / (p[1] * p[8] * p[2])
    }

    #[test]
    fn cartpole_conserves_energy_without_input_under_rk4() {
        let p = CartPole::DEFAULTS;
        let x0 = [0.0, 2.0, 0.3, -1.5];
        let coarse = drift(&p, &x0, 0.01, 1000);
        let fine = drift(&p, &x0, 0.005, 2000);
        eprintln!(
            "cart-pole energy drift / (mp g l) over 10 s: dt 0.01 {coarse:.2e}, dt 0.005 {fine:.2e}, ratio {:.1}",
            coarse / fine
        );
        // Measured 2.3e-6 (dt 0.01) and 8.1e-8 (dt 0.005).
        assert!(coarse < 5e-6, "drift {coarse:e}");
        assert!(coarse / fine > 12.0, "ratio {}", coarse / fine);
        // With a force the energy changes at rate ∇E·f = u ẋ (a central difference of E
        // along the model's vector field).
        let u = 1.7;
        let mut f = [0.0; 4];
        Model::dynamics(&CartPole::new(), Stage::default(), &x0, &[u], &p, &mut f);
        let h = 1e-6;
        let along = |s: f64| -> Vec<f64> { x0.iter().zip(&f).map(|(a, b)| a + s * b).collect() };
        let rate = (CartPole::energy(&along(h), &p) - CartPole::energy(&along(-h), &p)) / (2.0 * h);
        assert!(
            (rate - u * x0[2]).abs() < 1e-7,
            "dE/dt {rate} vs u ẋ {}",
            u * x0[2]
        );
    }
}
