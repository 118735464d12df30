//! The 6-DoF quadrotor of the thesis's reference code (thesis Appendix A.3, spec §6.4), with the
//! rigid-body kinematics and conventions of [`oclab_env_kit::rigid_body`].

use oclab_env_kit::rigid_body::{attitude_error_to_level, attitude_rates, dcm_row};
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
/// means adding one. [`Quadrotor::per_axis`] weighs each axis of `r`, `v` and `ω` on its own
/// (thesis eq. 4.43).
pub struct Quadrotor {
    info: ModelInfo,
    /// Whether `r`, `v` and `ω` have a weight per axis ([`Quadrotor::PER_AXIS`]).
    per_axis: bool,
}

impl Quadrotor {
    /// Parameter names, in θ order: inertia, mass, arm length `l`, yaw-torque coefficient `c`,
    /// cost weights, gravity.
    pub const PARAMS: [&'static str; 12] = [
        "Jx", "Jy", "Jz", "mass", "l", "c", "wr", "wv", "wq", "ww", "wthrust", "g",
    ];
    /// Reference values of [`Self::PARAMS`] (the planning task; `c = 0.01` as in every reference
    /// experiment, not the thesis's 0.1).
    pub const DEFAULTS: [f64; 12] = [1.0, 1.0, 1.0, 1.0, 0.4, 0.01, 1.0, 1.0, 5.0, 1.0, 0.1, 10.0];

    /// The parameters of [`Quadrotor::per_axis`]: [`Self::PARAMS`] with `wr`, `wv`, `ww` the
    /// x-axis weights (same places, so every other index is the same), then the y- and z-axis
    /// ones.
    pub const PER_AXIS: [&'static str; 18] = [
        "Jx", "Jy", "Jz", "mass", "l", "c", "wr_x", "wv_x", "wq", "ww_x", "wthrust", "g", "wr_y",
        "wr_z", "wv_y", "wv_z", "ww_y", "ww_z",
    ];
    /// Defaults of [`Self::PER_AXIS`]: each axis weighed as [`Self::DEFAULTS`] weighs its block.
    pub const PER_AXIS_DEFAULTS: [f64; 18] = [
        1.0, 1.0, 1.0, 1.0, 0.4, 0.01, 1.0, 1.0, 5.0, 1.0, 0.1, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
    ];
    /// θ indices of the weights on r, v and ω along x, y, z in [`Self::PER_AXIS`].
    const AXIS_WEIGHTS: [[usize; 3]; 3] = [[6, 12, 13], [7, 14, 15], [9, 16, 17]];

    /// The model with the reference variable names.
    pub fn new() -> Self {
        Self::with_params(&Self::PARAMS, false)
    }

    /// The model whose cost weighs each axis of `r`, `v` and `ω` on its own (thesis eq. 4.43,
    /// the sparse-demonstration experiment of Table 4.5): parameters [`Self::PER_AXIS`].
    pub fn per_axis() -> Self {
        Self::with_params(&Self::PER_AXIS, true)
    }

    fn with_params(params: &[&str], per_axis: bool) -> Self {
        Self {
            info: ModelInfo::new(
                &[
                    "rx", "ry", "rz", "vx", "vy", "vz", "q0", "q1", "q2", "q3", "wx", "wy", "wz",
                ],
                &["T1", "T2", "T3", "T4"],
                params,
            ),
            per_axis,
        }
    }

    /// `Σ w_j a_j²` over the three axes of block `block` (0: r, 1: v, 2: ω) of `x`.
    fn weighted<D: Scalar>(&self, a: &[D], p: &[D], block: usize) -> D {
        if self.per_axis {
            let w = Self::AXIS_WEIGHTS[block];
            (0..3).fold(D::from(0.0), |s, j| s + p[w[j]] * a[j] * a[j])
        } else {
            p[Self::AXIS_WEIGHTS[block][0]] * a.iter().fold(D::from(0.0), |s, &v| s + v * v)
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
        // C_{I/B} e_z is the third row of C_{B/I}.
        let thrust_axis = dcm_row(&x[6..10], 2);
        for i in 0..3 {
            dxdt[i] = x[3 + i];
            dxdt[3 + i] = thrust_axis[i] * thrust / mass;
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
        // tr(I − C_gᵀ C) with the level goal C_g = I.
        let attitude = attitude_error_to_level(&x[6..10]);
        self.weighted(&x[0..3], p, 0)
            + self.weighted(&x[3..6], p, 1)
            + p[8] * attitude
            + self.weighted(&x[10..13], p, 2)
    }
}
