//! The 6-DoF rocket powered landing of the thesis's reference code (thesis §3.10.5, spec §6.5).
//!
//! The rigid-body conventions of [`oclab_env_kit::rigid_body`]; the inertial x axis points up.

use crate::features::tilt;
use oclab_env_kit::rigid_body::{attitude_rates, dcm_body_from_inertial};
use oclab_oc::{Model, ModelInfo, Scalar, Stage};

/// A rocket with a gimballed engine at its tail, body-frame thrust `T_B = [Tx, Ty, Tz]`, state
/// `[r_I, v_I, q_{B/I}, ω_B]` (n = 13; the mass is a parameter, constant over the short final
/// descent), inertial x up.
///
/// Dynamics: `ṙ = v`, `v̇ = C_{I/B} T_B / m + [−g, 0, 0]`, `q̇ = ½Ω(ω)q`,
/// `ω̇ = J⁻¹(r_T × T_B − ω × Jω)` with the engine at `r_T = [−l/2, 0, 0]` from the centre of mass.
///
/// Cost: `w_r‖r‖² + w_v‖v‖² + w_tilt·tilt + w_side(Ty² + Tz²) + w_w‖ω‖² + w_thrust‖T‖²`, where
/// `tilt = (e_yᵀC_{I/B}e_x)² + (e_zᵀC_{I/B}e_x)²` is how far the body axis leans off vertical;
/// final cost without the side and thrust terms. The goal is fixed, as in the reference: the
/// origin, at rest, upright.
pub struct Rocket {
    info: ModelInfo,
}

impl Rocket {
    /// Parameter names, in θ order: inertia, mass, length `l`, cost weights, gravity.
    pub const PARAMS: [&'static str; 12] = [
        "Jx", "Jy", "Jz", "mass", "l", "wr", "wv", "wtilt", "wside", "ww", "wthrust", "g",
    ];
    /// Reference values of [`Self::PARAMS`] (the imitation-learning demo's θ*, `w_thrust = 0.1`).
    pub const DEFAULTS: [f64; 12] = [0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 50.0, 1.0, 1.0, 0.1, 10.0];

    /// The model with the reference variable names.
    pub fn new() -> Self {
        Self {
            info: ModelInfo::new(
                &[
                    "rx", "ry", "rz", "vx", "vy", "vz", "q0", "q1", "q2", "q3", "wx", "wy", "wz",
                ],
                &["Tx", "Ty", "Tz"],
                &Self::PARAMS,
            ),
        }
    }
}

impl Default for Rocket {
    fn default() -> Self {
        Self::new()
    }
}

/// Sum of squares.
fn sq<D: Scalar>(v: &[D]) -> D {
    v.iter().fold(D::from(0.0), |s, &a| s + a * a)
}

impl Model for Rocket {
    const DIRECTIONS: Option<usize> = Some(16);
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        let (mass, l, g) = (p[3], p[4], p[11]);
        let cbi = dcm_body_from_inertial(&x[6..10]);
        for i in 0..3 {
            dxdt[i] = x[3 + i];
            // (C_{I/B} T)_i = Σ_k C_{B/I}[k][i] T_k.
            dxdt[3 + i] = (cbi[0][i] * u[0] + cbi[1][i] * u[1] + cbi[2][i] * u[2]) / mass;
        }
        dxdt[3] -= g;
        // r_T × T with r_T = [−l/2, 0, 0].
        let half_l = l * 0.5;
        let torque = [D::from(0.0), half_l * u[2], -half_l * u[1]];
        let (dq, dw) = dxdt[6..].split_at_mut(4);
        attitude_rates(&x[6..10], &x[10..13], [p[0], p[1], p[2]], torque, dq, dw);
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        self.final_cost(x, p) + p[8] * sq(&u[1..3]) + p[10] * sq(u)
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        p[5] * sq(&x[0..3]) + p[6] * sq(&x[3..6]) + p[7] * tilt(&x[6..10]) + p[9] * sq(&x[10..13])
    }
}
