//! The squat human's bodies, for rerun recordings and collision checks (conventions:
//! [`oclab_env_kit::geometry`]).

use oclab_core::scene::{Axis, Body, Geometry, Shape};
use oclab_env_kit::geometry::body;
use std::sync::Arc;

/// The squat human ([`crate::Squat`]): its shank, thigh and head-arms-trunk as
/// capsules placed by the body's forward kinematics at the model's θ, in the x–y plane with
/// y up.
#[derive(Clone, Debug)]
pub struct SquatGeometry {
    /// The model.
    pub squat: Arc<crate::Squat>,
}

impl Geometry for SquatGeometry {
    fn bodies(&self, x: &[f64], _: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        if x.len() < 3 || p.len() < oclab_oc::Model::info(self.squat.as_ref()).params.len() {
            return Vec::new();
        }
        let chain = self.squat.body();
        chain
            .link_segments(&x[..3], &self.squat.body_params(p))
            .into_iter()
            .zip(chain.link_names())
            .zip([0.05, 0.07, 0.12])
            .map(|(((from, to), name), radius)| body(name, Shape::Capsule { from, to, radius }))
            .collect()
    }
    fn up(&self) -> Axis {
        Axis::Y
    }
}
