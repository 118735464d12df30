//! The 6-DoF quadrotor of the thesis's reference code (thesis Appendix A.3, spec §6.4), plus the
//! rigid-body attitude kinematics it shares with the rocket.
//!
//! Conventions (the reference's, spec §6.4): quaternions are scalar-first `[q0, q1, q2, q3]`,
//! `C_{B/I}(q)` maps inertial vectors into the body frame and `C_{I/B} = C_{B/I}ᵀ`,
//! `q̇ = ½ Ω(ω_B) q` with `ω_B` the body angular rate, `J = diag(Jx, Jy, Jz)`.

use oclab_oc::{Fixed, Model, ModelInfo, Scalar, Stage};

/// The direction cosine matrix `C_{B/I}(q)` (inertial → body) of a scalar-first quaternion,
/// exactly as in the reference; `m[i][j]` is row i, column j.
///
/// It is not normalized by `‖q‖`: the dynamics keep `‖q‖ = 1` only up to integration error,
/// and the reference's costs use this same unnormalized form.
pub(crate) fn dcm_body_from_inertial<D: Scalar>(q: &[D]) -> [[D; 3]; 3] {
    let (q0, q1, q2, q3) = (q[0], q[1], q[2], q[3]);
    let one = D::from(1.0);
    [
        [
            one - (q2 * q2 + q3 * q3) * 2.0,
            (q1 * q2 + q0 * q3) * 2.0,
            (q1 * q3 - q0 * q2) * 2.0,
        ],
        [
            (q1 * q2 - q0 * q3) * 2.0,
            one - (q1 * q1 + q3 * q3) * 2.0,
            (q2 * q3 + q0 * q1) * 2.0,
        ],
        [
            (q1 * q3 + q0 * q2) * 2.0,
            (q2 * q3 - q0 * q1) * 2.0,
            one - (q1 * q1 + q2 * q2) * 2.0,
        ],
    ]
}

/// Attitude part of a rigid body's state derivative: writes `q̇ = ½ Ω(ω) q` into `dq` (length 4)
/// and `ω̇ = J⁻¹(M − ω × Jω)` into `dw` (length 3), with `J = diag(j)` and body torque `torque`.
pub(crate) fn attitude_rates<D: Scalar>(
    q: &[D],
    w: &[D],
    j: [D; 3],
    torque: [D; 3],
    dq: &mut [D],
    dw: &mut [D],
) {
    let (q0, q1, q2, q3) = (q[0], q[1], q[2], q[3]);
    let (wx, wy, wz) = (w[0], w[1], w[2]);
    // Rows of Ω(ω) = [[0,−ωx,−ωy,−ωz],[ωx,0,ωz,−ωy],[ωy,−ωz,0,ωx],[ωz,ωy,−ωx,0]] times q.
    dq[0] = (-wx * q1 - wy * q2 - wz * q3) * 0.5;
    dq[1] = (wx * q0 + wz * q2 - wy * q3) * 0.5;
    dq[2] = (wy * q0 - wz * q1 + wx * q3) * 0.5;
    dq[3] = (wz * q0 + wy * q1 - wx * q2) * 0.5;
    // [ω]× Jω written out for a diagonal J.
    let (jx, jy, jz) = (j[0], j[1], j[2]);
    dw[0] = (torque[0] - (jz - jy) * wy * wz) / jx;
    dw[1] = (torque[1] - (jx - jz) * wz * wx) / jy;
    dw[2] = (torque[2] - (jy - jx) * wx * wy) / jz;
}

/// The scalar-first unit quaternion of a rotation by `angle` radians about `axis`:
/// `[cos(a/2), sin(a/2)·axis/‖axis‖]` (the reference's `toQuaternion`).
///
/// The axis is normalized here, so its length does not matter; a zero axis has no direction
/// and gives NaN entries (as in the reference), which `Problem::new` rejects as a non-finite
/// initial state.
pub fn quaternion_from_axis_angle(angle: f64, axis: [f64; 3]) -> [f64; 4] {
    let norm = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let s = (angle / 2.0).sin() / norm;
    [(angle / 2.0).cos(), s * axis[0], s * axis[1], s * axis[2]]
}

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
    type Directions = Fixed<17>;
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

#[cfg(test)]
mod tests {
    use super::*;
    use oclab_oc::{finite_diff, solve, DdpOptions, Discretization, DynModel, Problem};

    fn state(r: [f64; 3], v: [f64; 3], q: [f64; 4], w: [f64; 3]) -> Vec<f64> {
        r.iter().chain(&v).chain(&q).chain(&w).copied().collect()
    }

    fn simulate(
        model: &Quadrotor,
        disc: &Discretization,
        x0: &[f64],
        u: &[f64],
        p: &[f64],
        steps: usize,
    ) -> Vec<Vec<f64>> {
        let mut xs = vec![x0.to_vec()];
        for _ in 0..steps {
            let next = model
                .step(disc, Stage::default(), xs.last().unwrap(), u, p)
                .as_slice()
                .to_vec();
            xs.push(next);
        }
        xs
    }

    #[test]
    fn hover_thrust_holds_the_state() {
        let model = Quadrotor::new();
        let p = Quadrotor::DEFAULTS;
        let hover = p[3] * p[11] / 4.0;
        let x0 = state([1.0, -2.0, 3.0], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
        let xs = simulate(
            &model,
            &Discretization::rk4(0.01),
            &x0,
            &[hover; 4],
            &p,
            100,
        );
        let drift = xs
            .iter()
            .flat_map(|x| x.iter().zip(&x0).map(|(a, b)| (a - b).abs()))
            .fold(0.0, f64::max);
        eprintln!("quadrotor hover drift over 100 RK4 steps: {drift:e}");
        assert!(drift < 1e-12, "drift {drift:e}");
    }

    #[test]
    fn rk4_keeps_the_quaternion_unit() {
        let model = Quadrotor::new();
        let q = quaternion_from_axis_angle(0.7, [1.0, 2.0, 3.0]);
        let x0 = state([0.0; 3], [0.0; 3], q, [0.5, -0.3, 0.8]);
        let xs = simulate(
            &model,
            &Discretization::rk4(0.01),
            &x0,
            &[3.0, 2.0, 2.5, 2.8],
            &Quadrotor::DEFAULTS,
            200,
        );
        let worst = xs
            .iter()
            .map(|x| ((x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9]).sqrt() - 1.0).abs())
            .fold(0.0, f64::max);
        eprintln!("quadrotor max | |q| - 1 | over 200 RK4 steps of 0.01: {worst:e}");
        assert!(worst < 1e-10, "norm drift {worst:e}");
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let model = Quadrotor::new();
        let q = quaternion_from_axis_angle(0.9, [1.0, -2.0, 0.5]);
        let x = state([0.3, -0.2, 1.1], [0.4, -0.5, 0.2], q, [0.3, -0.7, 0.4]);
        let u = [2.1, 3.0, 2.4, 2.7];
        // Unequal inertias so the gyroscopic term is exercised.
        let mut p = Quadrotor::DEFAULTS;
        p[..3].copy_from_slice(&[1.2, 0.9, 1.5]);
        let lam: Vec<f64> = (0..13).map(|i| 0.5 * ((i + 1) as f64).sin()).collect();
        for disc in [Discretization::euler(0.1), Discretization::rk4(0.1)] {
            for (block, err) in
                finite_diff::derivatives(&model, &disc, Stage::default(), &x, &u, &p, &lam)
            {
                eprintln!("quadrotor {:?} {block}: {err:.1e}", disc.integrator);
                assert!(
                    err <= 1e-6,
                    "{:?} {block}: rel err {err:e}",
                    disc.integrator
                );
            }
        }
    }

    #[test]
    fn ddp_solves_the_planning_task() {
        let model = Quadrotor::new();
        let x0 = state([-8.0, -6.0, 9.0], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
        let problem = Problem::new(
            &model,
            Discretization::euler(0.1),
            Quadrotor::DEFAULTS.to_vec(),
            x0,
            35,
        )
        .unwrap();
        let opts = DdpOptions::default();
        let cold = solve(&problem, None, &opts).unwrap();
        let hover = vec![problem.zero_controls()[0].add_scalar(2.5); 35];
        let warm = solve(&problem, Some(&hover), &opts).unwrap();
        for (start, sol) in [("zero", &cold), ("hover", &warm)] {
            eprintln!(
                "quadrotor planning from {start} controls: cost {:.10} iterations {} residual {:e}",
                sol.cost, sol.iterations, sol.pmp_residual
            );
            assert!(sol.pmp_residual <= 1e-9);
        }
        // Both starts (and iLQR) reach the same optimum; the reference does not publish it.
        assert!((cold.cost - warm.cost).abs() < 1e-6);
        assert!(
            (cold.cost - 3122.9994008482).abs() < 1e-6,
            "cost {}",
            cold.cost
        );
    }

    #[test]
    fn roll_torque_and_free_fall_have_the_right_signs() {
        let model = Quadrotor::new();
        let p = Quadrotor::DEFAULTS;
        let x0 = state([0.0; 3], [0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3]);
        // T4 > T2: rotor 4 sits on +y, so the torque is +x, ω_x grows, the body rotates
        // positively about x (q1 > 0) and its thrust axis tips toward −y.
        let mut dx = vec![0.0; 13];
        Model::dynamics(
            &model,
            Stage::default(),
            &x0,
            &[2.5, 2.0, 2.5, 3.0],
            &p,
            &mut dx,
        );
        assert!((dx[10] - 1.0 * p[4] / 2.0 / p[0]).abs() < 1e-15 && dx[11] == 0.0);
        let xs = simulate(
            &model,
            &Discretization::rk4(0.01),
            &x0,
            &[2.5, 2.0, 2.5, 3.0],
            &p,
            50,
        );
        let last = xs.last().unwrap();
        assert!(
            last[7] > 0.0 && last[4] < 0.0,
            "q1 {} vy {}",
            last[7],
            last[4]
        );
        // Rotors 1 and 3 spin the body about +z.
        Model::dynamics(
            &model,
            Stage::default(),
            &x0,
            &[3.0, 2.0, 3.0, 2.0],
            &p,
            &mut dx,
        );
        assert!(dx[12] > 0.0);
        // Zero thrust: free fall at −g along z (RK4 is exact for constant acceleration).
        let xs = simulate(&model, &Discretization::rk4(0.01), &x0, &[0.0; 4], &p, 100);
        let last = xs.last().unwrap();
        assert!((last[5] + p[11]).abs() < 1e-12 && (last[2] + 0.5 * p[11]).abs() < 1e-12);
    }

    #[test]
    fn torque_free_tumbling_conserves_inertial_angular_momentum() {
        // L_I = C_{I/B} J ω is constant without torque only if the Euler equation's
        // gyroscopic sign and the quaternion kinematics agree with C_{B/I}'s convention.
        let model = Quadrotor::new();
        let mut p = Quadrotor::DEFAULTS;
        p[..3].copy_from_slice(&[1.0, 2.0, 3.0]);
        let q = quaternion_from_axis_angle(0.4, [0.0, 1.0, 1.0]);
        let x0 = state([0.0; 3], [0.0; 3], q, [0.3, 1.0, -0.5]);
        let momentum = |x: &[f64]| {
            let c = dcm_body_from_inertial(&x[6..10]);
            let jw = [p[0] * x[10], p[1] * x[11], p[2] * x[12]];
            (0..3)
                .map(|i| (0..3).map(|k| c[k][i] * jw[k]).sum::<f64>())
                .collect::<Vec<_>>()
        };
        let l0 = momentum(&x0);
        let xs = simulate(&model, &Discretization::rk4(0.01), &x0, &[0.0; 4], &p, 500);
        let worst = xs
            .iter()
            .map(|x| {
                momentum(x)
                    .iter()
                    .zip(&l0)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        eprintln!("quadrotor torque-free |ΔL_I| over 500 RK4 steps: {worst:e}");
        assert!(worst < 1e-8, "angular momentum drift {worst:e}");
    }

    #[test]
    fn axis_angle_quaternion_is_unit_and_normalizes_the_axis() {
        let q = quaternion_from_axis_angle(1.0, [0.0, 2.0, -2.0]);
        let s = (0.5_f64).sin() / 2.0_f64.sqrt();
        assert!((q[0] - 0.5_f64.cos()).abs() < 1e-15 && q[1] == 0.0);
        assert!((q[2] - s).abs() < 1e-15 && (q[3] + s).abs() < 1e-15);
        assert_eq!(
            Quadrotor::new().info.params.len(),
            Quadrotor::DEFAULTS.len()
        );
    }
}
