//! The quadrotor's weighted-feature cost (`cost = "features"`).

use oclab_env_kit::features::{
    poly, position_poly_specs, sq, sum_sq, Family, FeatureSet, FeatureSpec,
};
use oclab_env_kit::rigid_body::attitude_error_to_level as attitude_error;
use oclab_oc::Scalar;

/// Quadrotor features (state `[r, v, q, ω]`, goal `r_g` at rest, level; `r_g` the origin
/// unless [`QuadrotorFeatures::goal`] moves it).
///
/// * `distance`: `[‖r − r_g‖², ‖v‖², tr(I − C(q)), ‖ω‖², ‖T‖²]`, defaults the environment's
///   `[1, 1, 5, 1, 0.1]`;
/// * `poly`: `[s·rx², rx, s·ry², ry, s·rz², rz, ‖T‖²]` in world coordinates (spec ch. 5 eq. 5.59;
///   `s` = [`QuadrotorFeatures::square_factor`], the thesis code's ½), defaults
///   `[1, 0, 1, 0, 1, 0, 0.1]`;
///
/// final features `[‖r − r_g‖², ‖v‖², tr(I − C(q)), ‖ω‖²]`, defaults `[1, 1, 5, 1]`
/// (`distance`) and `[1, 10, 100, 10]` (`poly`, spec eq. 5.58).
#[derive(Clone, Copy, Debug)]
pub struct QuadrotorFeatures {
    /// The feature family.
    pub family: Family,
    /// The goal position `r_g` \[m\].
    pub goal: [f64; 3],
    /// The factor `s` on the squares of `poly`.
    pub square_factor: f64,
}

impl QuadrotorFeatures {
    /// `family` with the goal at the origin and `s = 1`.
    pub fn new(family: Family) -> Self {
        Self {
            family,
            goal: [0.0; 3],
            square_factor: 1.0,
        }
    }

    fn goal_distance<D: Scalar>(&self, r: &[D]) -> D {
        r.iter()
            .zip(self.goal)
            .fold(D::from(0.0), |s, (&a, g)| s + sq(a - g))
    }
}

impl FeatureSet for QuadrotorFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.family {
            Family::Distance => {
                let mut out = self.terminal_specs();
                out.push(FeatureSpec::new("u_sq", 0.1, "‖T‖²"));
                out
            }
            Family::Poly => position_poly_specs(),
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        let w = match self.family {
            Family::Distance => [1.0, 1.0, 5.0, 1.0],
            Family::Poly => [1.0, 10.0, 100.0, 10.0],
        };
        vec![
            FeatureSpec::new("r_sq", w[0], "‖r − r_g‖²"),
            FeatureSpec::new("v_sq", w[1], "‖v‖²"),
            FeatureSpec::new("att", w[2], "tr(I − C_{B/I}(q))"),
            FeatureSpec::new("w_sq", w[3], "‖ω‖²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.family {
            Family::Distance => {
                let mut out = self.terminal(x);
                out.push(sum_sq(u));
                out
            }
            Family::Poly => {
                let mut out = poly(&x[..3], u);
                for i in [0, 2, 4] {
                    out[i] *= self.square_factor;
                }
                out
            }
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![
            self.goal_distance(&x[0..3]),
            sum_sq(&x[3..6]),
            attitude_error(&x[6..10]),
            sum_sq(&x[10..13]),
        ]
    }
}
