//! The two-link arm in the closed form of the thesis's reference code: the oracle the
//! URDF-driven arm is checked against.

use oclab_oc::{Model, ModelInfo, Scalar, Stage};
use std::f64::consts::FRAC_PI_2;

/// Two uniform rods (centre of mass at half length, inertia `m l²/12`), joint torques.
/// Cost `w_q1 (q1 − π/2)² + w_q2 q2² + w_dq1 q̇1² + w_dq2 q̇2² + w_u ‖τ‖²`.
pub struct ArmClosedForm {
    info: ModelInfo,
}

impl ArmClosedForm {
    /// Parameter names, in θ order.
    pub const PARAMS: [&'static str; 10] = [
        "l1", "m1", "l2", "m2", "wq1", "wq2", "wdq1", "wdq2", "wu", "g",
    ];
    /// Reference values of [`Self::PARAMS`] (chapter 3: horizontal plane, g = 0).
    pub const DEFAULTS: [f64; 10] = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.01, 0.0];

    /// The model with the reference variable names.
    pub fn new() -> Self {
        Self {
            info: ModelInfo::new(
                &["q1", "q2", "dq1", "dq2"],
                &["tau1", "tau2"],
                &Self::PARAMS,
            ),
        }
    }
}

impl Default for ArmClosedForm {
    fn default() -> Self {
        Self::new()
    }
}

/// Goal-weighted cost shared by the arm models.
pub(crate) fn arm_cost<D: Scalar>(x: &[D], p: &[D]) -> D {
    let e1 = x[0] - FRAC_PI_2;
    p[4] * e1 * e1 + p[5] * x[1] * x[1] + p[6] * x[2] * x[2] + p[7] * x[3] * x[3]
}

impl Model for ArmClosedForm {
    const DIRECTIONS: Option<usize> = Some(6);
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        let (l1, m1, l2, m2, g) = (p[0], p[1], p[2], p[3], p[9]);
        let (q1, q2, dq1, dq2) = (x[0], x[1], x[2], x[3]);
        let (r1, r2) = (l1 * 0.5, l2 * 0.5);
        let (i1, i2) = (m1 * l1 * l1 / 12.0, m2 * l2 * l2 / 12.0);
        let c2 = q2.cos();
        let m11 = m1 * r1 * r1 + i1 + m2 * (l1 * l1 + r2 * r2 + l1 * r2 * c2 * 2.0) + i2;
        let m12 = m2 * (r2 * r2 + l1 * r2 * c2) + i2;
        let m22 = m2 * r2 * r2 + i2;
        let h = m2 * l1 * r2 * q2.sin();
        let cq1 = -h * dq2 * dq2 - h * dq1 * dq2 * 2.0;
        let cq2 = h * dq1 * dq1;
        let g1 = m1 * r1 * g * q1.cos() + m2 * g * (r2 * (q1 + q2).cos() + l1 * q1.cos());
        let g2 = m2 * g * r2 * (q1 + q2).cos();
        let b1 = u[0] - cq1 - g1;
        let b2 = u[1] - cq2 - g2;
        let det = m11 * m22 - m12 * m12;
        dxdt[0] = dq1;
        dxdt[1] = dq2;
        dxdt[2] = (m22 * b1 - m12 * b2) / det;
        dxdt[3] = (m11 * b2 - m12 * b1) / det;
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        arm_cost(x, p) + p[8] * (u[0] * u[0] + u[1] * u[1])
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        arm_cost(x, p)
    }
}
