//! Rigid-body attitude kinematics shared by the quadrotor and the rocket (the conventions of
//! the reference code, spec §6.4): quaternions are scalar-first `[q0, q1, q2, q3]`,
//! `C_{B/I}(q)` maps inertial vectors into the body frame and `C_{I/B} = C_{B/I}ᵀ`,
//! `q̇ = ½ Ω(ω_B) q` with `ω_B` the body angular rate, `J = diag(Jx, Jy, Jz)`.

use oclab_oc::Scalar;

/// The direction cosine matrix `C_{B/I}(q)` (inertial → body) of a scalar-first quaternion,
/// exactly as in the reference; `m[i][j]` is row i, column j.
///
/// It is not normalized by `‖q‖`: the dynamics keep `‖q‖ = 1` only up to integration error,
/// and the reference's costs use this same unnormalized form.
pub fn dcm_body_from_inertial<D: Scalar>(q: &[D]) -> [[D; 3]; 3] {
    [dcm_row(q, 0), dcm_row(q, 1), dcm_row(q, 2)]
}

/// Row `i` of [`dcm_body_from_inertial`]: `C_{I/B} e_i`, body axis `i` in inertial
/// coordinates, without the other six entries (which the models' derivative passes would pay
/// for).
#[inline(always)]
pub fn dcm_row<D: Scalar>(q: &[D], i: usize) -> [D; 3] {
    // Written out rather than `[0, 1, 2].map(…)`, whose copies through `try_map` cost the
    // rocket's dynamics a third more.
    [dcm_entry(q, i, 0), dcm_entry(q, i, 1), dcm_entry(q, i, 2)]
}

/// `tr(I − C_{B/I}(q)) = 3 − Σ_i C_ii`: the attitude error to the level, unrotated attitude
/// (the identity quaternion), from the diagonal of [`dcm_body_from_inertial`] alone.
pub fn attitude_error_to_level<D: Scalar>(q: &[D]) -> D {
    D::from(3.0) - dcm_entry(q, 0, 0) - dcm_entry(q, 1, 1) - dcm_entry(q, 2, 2)
}

/// Entry `(i, j)` of [`dcm_body_from_inertial`]; inlined so that a constant `(i, j)` leaves
/// only its own formula.
#[inline(always)]
fn dcm_entry<D: Scalar>(q: &[D], i: usize, j: usize) -> D {
    let (q0, q1, q2, q3) = (q[0], q[1], q[2], q[3]);
    let one = D::from(1.0);
    match (i, j) {
        (0, 0) => one - (q2 * q2 + q3 * q3) * 2.0,
        (0, 1) => (q1 * q2 + q0 * q3) * 2.0,
        (0, 2) => (q1 * q3 - q0 * q2) * 2.0,
        (1, 0) => (q1 * q2 - q0 * q3) * 2.0,
        (1, 1) => one - (q1 * q1 + q3 * q3) * 2.0,
        (1, 2) => (q2 * q3 + q0 * q1) * 2.0,
        (2, 0) => (q1 * q3 + q0 * q2) * 2.0,
        (2, 1) => (q2 * q3 - q0 * q1) * 2.0,
        _ => one - (q1 * q1 + q2 * q2) * 2.0,
    }
}

/// Attitude part of a rigid body's state derivative: writes `q̇ = ½ Ω(ω) q` into `dq` (length 4)
/// and `ω̇ = J⁻¹(M − ω × Jω)` into `dw` (length 3), with `J = diag(j)` and body torque `torque`.
pub fn attitude_rates<D: Scalar>(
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
