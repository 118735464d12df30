//! The cart-pole's weighted-feature cost (`cost = "features"`).

use oclab_env_kit::features::{poly, poly_specs, sq, Family, FeatureSet, FeatureSpec};
use oclab_oc::Scalar;
use std::f64::consts::PI;

/// Cart-pole features (state `[x, q, dx, dq]`, goal `x = 0, q = π`).
///
/// * `distance`: `[x², (q − π)², dx², dq², u²]`, defaults the environment's `[1, 6, 1, 1, 0.1]`;
/// * `poly`: `[x², x, q², q, dx², dx, dq², dq, u²]`, defaults the expansion of `distance`
///   (`6(q − π)² = 6q² − 12πq + const`), so both start from the same optimum;
///
/// final features `[x², (q − π)², dx², dq²]`, defaults `[1, 6, 1, 1]`.
#[derive(Clone, Copy, Debug)]
pub struct CartPoleFeatures(pub Family);

impl FeatureSet for CartPoleFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.0 {
            Family::Distance => vec![
                FeatureSpec::new("x_sq", 1.0, "x²"),
                FeatureSpec::new("q_err_sq", 6.0, "(q − π)²"),
                FeatureSpec::new("dx_sq", 1.0, "dx²"),
                FeatureSpec::new("dq_sq", 1.0, "dq²"),
                FeatureSpec::new("u_sq", 0.1, "u²"),
            ],
            Family::Poly => poly_specs(
                &["x", "q", "dx", "dq"].map(String::from),
                &[1.0, 6.0, 1.0, 1.0],
                &[0.0, -12.0 * PI, 0.0, 0.0],
                0.1,
            ),
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        vec![
            FeatureSpec::new("x_sq", 1.0, "x²"),
            FeatureSpec::new("q_err_sq", 6.0, "(q − π)²"),
            FeatureSpec::new("dx_sq", 1.0, "dx²"),
            FeatureSpec::new("dq_sq", 1.0, "dq²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.0 {
            Family::Distance => vec![sq(x[0]), sq(x[1] - PI), sq(x[2]), sq(x[3]), sq(u[0])],
            Family::Poly => poly(&x[..4], u),
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![sq(x[0]), sq(x[1] - PI), sq(x[2]), sq(x[3])]
    }
}
