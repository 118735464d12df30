//! The arm's bodies, for rerun recordings and collision checks (conventions:
//! [`oclab_env_kit::geometry`]).

use crate::UrdfArm;
use oclab_core::scene::{Body, Geometry, Shape};
use oclab_env_kit::geometry::body;
use std::sync::Arc;

/// The URDF arm: one capsule per moving link, from its joint to the next joint (the last one
/// to the tip), named after the URDF link, placed by [`UrdfArm::link_segments`] (the
/// differentiable forward kinematics). With a control, `torque<i>` arrows along each joint's
/// world axis would need the axes; they are left out: torques show as numbers in rerun.
#[derive(Clone, Debug)]
pub struct ArmGeometry {
    /// The arm.
    pub arm: Arc<UrdfArm>,
    /// Radius of every link \[m\] (the bundled URDFs draw 0.04 m cylinders).
    pub radius: f64,
}

impl ArmGeometry {
    /// The geometry of `arm` with 0.04 m links.
    pub fn new(arm: Arc<UrdfArm>) -> Self {
        Self { arm, radius: 0.04 }
    }
}

impl Geometry for ArmGeometry {
    fn bodies(&self, x: &[f64], _: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        let k = self.arm.dof();
        if x.len() < k || p.len() < self.arm.defaults().len() {
            return Vec::new();
        }
        self.arm
            .link_segments(&x[..k], p)
            .into_iter()
            .zip(self.arm.link_names())
            .map(|((from, to), name)| {
                body(
                    name,
                    Shape::Capsule {
                        from,
                        to,
                        radius: self.radius,
                    },
                )
            })
            .collect()
    }
}
