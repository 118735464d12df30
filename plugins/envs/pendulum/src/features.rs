//! The pendulum's weighted-feature cost (`cost = "features"`).

use oclab_env_kit::features::{sq, Family, FeatureSet, FeatureSpec};
use oclab_oc::Scalar;
use std::f64::consts::PI;

/// Pendulum features (state `[q, dq]`, goal `q = π`).
///
/// * `distance`: `[(q − π)², dq², u²]`, defaults the environment's `[10, 1, 0.001]`;
/// * `poly`: `[q², q, dq², u²]` (spec ch. 5 §3.8.1), defaults `θ* = [0.5, 0.5, 0.5, 0.5]`;
///
/// final features `[(q − π)², dq²]` in both, defaults `[10, 1]` (`distance`) and `[10, 10]`
/// (`poly`, the chapter-5 final cost).
#[derive(Clone, Copy, Debug)]
pub struct PendulumFeatures(pub Family);

impl FeatureSet for PendulumFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.0 {
            Family::Distance => vec![
                FeatureSpec::new("q_err_sq", 10.0, "(q − π)²"),
                FeatureSpec::new("dq_sq", 1.0, "dq²"),
                FeatureSpec::new("u_sq", 0.001, "u²"),
            ],
            Family::Poly => vec![
                FeatureSpec::new("q_sq", 0.5, "q²"),
                FeatureSpec::new("q", 0.5, "q"),
                FeatureSpec::new("dq_sq", 0.5, "dq²"),
                FeatureSpec::new("u_sq", 0.5, "u²"),
            ],
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        let w = if self.0 == Family::Poly { 10.0 } else { 1.0 };
        vec![
            FeatureSpec::new("q_err_sq", 10.0, "(q − π)²"),
            FeatureSpec::new("dq_sq", w, "dq²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.0 {
            Family::Distance => vec![sq(x[0] - PI), sq(x[1]), sq(u[0])],
            Family::Poly => vec![sq(x[0]), x[0], sq(x[1]), sq(u[0])],
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![sq(x[0] - PI), sq(x[1])]
    }
}
