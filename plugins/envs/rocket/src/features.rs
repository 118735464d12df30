//! The rocket's weighted-feature cost (`cost = "features"`).

use oclab_env_kit::features::{poly, position_poly_specs, sum_sq, Family, FeatureSet, FeatureSpec};
use oclab_env_kit::rigid_body::dcm_row;
use oclab_oc::Scalar;

/// The rocket's tilt `(e_yᵀC_{I/B}e_x)² + (e_zᵀC_{I/B}e_x)²`: how far its body axis leans off
/// vertical (`e_yᵀC_{I/B}e_x = C_{B/I}[0][1]`, `e_zᵀC_{I/B}e_x = C_{B/I}[0][2]`).
pub(crate) fn tilt<D: Scalar>(q: &[D]) -> D {
    let nose = dcm_row(q, 0);
    nose[1] * nose[1] + nose[2] * nose[2]
}

/// Rocket features (state `[r, v, q, ω]`, goal the origin at rest, upright).
///
/// * `distance`: `[‖r‖², ‖v‖², tilt, Ty² + Tz², ‖ω‖², ‖T‖²]`, defaults the environment's
///   `[1, 1, 50, 1, 1, 0.1]`;
/// * `poly`: `[rx², rx, ry², ry, rz², rz, ‖T‖²]`, defaults `[1, 0, 1, 0, 1, 0, 0.1]`;
///
/// final features `[‖r‖², ‖v‖², tilt, ‖ω‖²]`, defaults `[1, 1, 50, 1]`.
#[derive(Clone, Copy, Debug)]
pub struct RocketFeatures(pub Family);

impl FeatureSet for RocketFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.0 {
            Family::Distance => vec![
                FeatureSpec::new("r_sq", 1.0, "‖r‖²"),
                FeatureSpec::new("v_sq", 1.0, "‖v‖²"),
                FeatureSpec::new("tilt", 50.0, "(C_{I/B}e_x)_y² + (C_{I/B}e_x)_z²"),
                FeatureSpec::new("side_sq", 1.0, "Ty² + Tz²"),
                FeatureSpec::new("w_sq", 1.0, "‖ω‖²"),
                FeatureSpec::new("u_sq", 0.1, "‖T‖²"),
            ],
            Family::Poly => position_poly_specs(),
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        vec![
            FeatureSpec::new("r_sq", 1.0, "‖r‖²"),
            FeatureSpec::new("v_sq", 1.0, "‖v‖²"),
            FeatureSpec::new("tilt", 50.0, "(C_{I/B}e_x)_y² + (C_{I/B}e_x)_z²"),
            FeatureSpec::new("w_sq", 1.0, "‖ω‖²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.0 {
            Family::Distance => vec![
                sum_sq(&x[0..3]),
                sum_sq(&x[3..6]),
                tilt(&x[6..10]),
                sum_sq(&u[1..3]),
                sum_sq(&x[10..13]),
                sum_sq(u),
            ],
            Family::Poly => poly(&x[..3], u),
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![
            sum_sq(&x[0..3]),
            sum_sq(&x[3..6]),
            tilt(&x[6..10]),
            sum_sq(&x[10..13]),
        ]
    }
}
