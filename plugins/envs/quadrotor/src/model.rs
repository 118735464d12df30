//! The 6-DoF quadrotor of the thesis's reference code (thesis Appendix A.3, spec §6.4), with the
//! rigid-body kinematics and conventions of [`oclab_env_kit::rigid_body`].

use oclab_env_kit::rigid_body::{attitude_rates, dcm_body_from_inertial};
use oclab_oc::{Model, ModelInfo, Scalar, Stage};

/// A quadrotor driven by four rotor thrusts `[T1, T2, T3, T4]` (rotors on the body axes +x, −y,
/// −x, +y at distance `l/2`), state `[r_I, v_I, q_{B/I}, ω_B]` (n = 13).
///
/// Dynamics: `ṙ = v`, `v̇ = C_{I/B}[0, 0, ΣT_i]/m + [0, 0, −g]`, `q̇ = ½Ω(ω)q`,
/// `ω̇ = J⁻¹(M − ω × Jω)` with `M = [(T4 − T2) l/2, (T3 − T1) l/2, (T1 − T2 + T3 − T4) c]`.
///
/// Cost: `w_r‖r‖² + w_v‖v‖² + w_q tr(I − C_{B/I}(q_g)ᵀC_{B/I}(q)) + w_w‖ω‖² + w_thrust‖T‖²`, final
/// cost without the thrust term. The goal is fixed, as in the reference: the origin at rest with
/// identity attitude `q_g = [1, 0, 0, 0]`; there is no goal field yet, so moving the goal
/// means adding one.
pub struct Quadrotor {
    info: ModelInfo,
}

/// Goal attitude `q_g` of the attitude-error term: identity.
const GOAL_ATTITUDE: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

impl Quadrotor {
    /// Parameter names, in θ order: inertia, mass, arm length `l`, yaw-torque coefficient `c`,
    /// cost weights, gravity.
    pub const PARAMS: [&'static str; 12] = [
        "Jx", "Jy", "Jz", "mass", "l", "c", "wr", "wv", "wq", "ww", "wthrust", "g",
    ];
    /// Reference values of [`Self::PARAMS`] (the planning task; `c = 0.01` as in every reference
    /// experiment, not the thesis's 0.1).
    pub const DEFAULTS: [f64; 12] = [1.0, 1.0, 1.0, 1.0, 0.4, 0.01, 1.0, 1.0, 5.0, 1.0, 0.1, 10.0];

    /// The model with the reference variable names.
    pub fn new() -> Self {
        Self {
            info: ModelInfo::new(
                &[
                    "rx", "ry", "rz", "vx", "vy", "vz", "q0", "q1", "q2", "q3", "wx", "wy", "wz",
                ],
                &["T1", "T2", "T3", "T4"],
                &Self::PARAMS,
            ),
        }
    }
}

impl Default for Quadrotor {
    fn default() -> Self {
        Self::new()
    }
}

impl Model for Quadrotor {
    const DIRECTIONS: Option<usize> = Some(17);
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        let (mass, l, c, g) = (p[3], p[4], p[5], p[11]);
        let half_l = l * 0.5;
        let thrust = u[0] + u[1] + u[2] + u[3];
        let torque = [
            (u[3] - u[1]) * half_l,
            (u[2] - u[0]) * half_l,
            (u[0] - u[1] + u[2] - u[3]) * c,
        ];
        let cbi = dcm_body_from_inertial(&x[6..10]);
        for i in 0..3 {
            dxdt[i] = x[3 + i];
            // C_{I/B} e_z is the third row of C_{B/I}.
            dxdt[3 + i] = cbi[2][i] * thrust / mass;
        }
        dxdt[5] -= g;
        let (dq, dw) = dxdt[6..].split_at_mut(4);
        attitude_rates(&x[6..10], &x[10..13], [p[0], p[1], p[2]], torque, dq, dw);
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        let thrust2 = u.iter().fold(D::from(0.0), |s, &t| s + t * t);
        self.final_cost(x, p) + p[10] * thrust2
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        let sq = |v: &[D]| v.iter().fold(D::from(0.0), |s, &a| s + a * a);
        let goal = dcm_body_from_inertial(&GOAL_ATTITUDE);
        let cbi = dcm_body_from_inertial(&x[6..10]);
        // tr(I − C_gᵀ C) = 3 − Σ_ij C_g[i][j] C[i][j].
        let mut attitude = D::from(3.0);
        for i in 0..3 {
            for j in 0..3 {
                attitude -= cbi[i][j] * goal[i][j];
            }
        }
        p[6] * sq(&x[0..3]) + p[7] * sq(&x[3..6]) + p[8] * attitude + p[9] * sq(&x[10..13])
    }
}
