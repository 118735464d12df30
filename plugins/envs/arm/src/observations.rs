//! The arm's observation maps: its joint angles and its end-effector position from the generic
//! forward kinematics.

use crate::UrdfArm;
use oclab_env_kit::observations::StateComponents;
use oclab_oc::{Observation, Scalar};
use std::sync::Arc;

/// The arm's tip (end-effector) position in the world frame, `[ee_x, ee_y, ee_z]`, from
/// [`UrdfArm::forward_kinematics`]: it depends on the link lengths in θ too.
#[derive(Clone, Debug)]
pub struct EndEffector {
    /// The arm.
    pub arm: Arc<UrdfArm>,
}

impl Observation for EndEffector {
    fn names(&self) -> Vec<String> {
        ["ee_x", "ee_y", "ee_z"].map(String::from).to_vec()
    }
    fn observe<D: Scalar>(&self, x: &[D], p: &[D]) -> Vec<D> {
        let k = self.arm.dof();
        let points = self.arm.forward_kinematics(&x[..k], p);
        points[k].to_vec()
    }
}

/// The arm's observation maps (one type, so that the assembly's wrappers stay generic).
#[derive(Clone, Debug)]
pub enum ArmObservation {
    /// Components of the state.
    State(StateComponents),
    /// The arm's end-effector position.
    EndEffector(EndEffector),
}

impl Observation for ArmObservation {
    fn names(&self) -> Vec<String> {
        match self {
            Self::State(o) => o.names(),
            Self::EndEffector(o) => o.names(),
        }
    }
    fn observe<D: Scalar>(&self, x: &[D], p: &[D]) -> Vec<D> {
        match self {
            Self::State(o) => o.observe(x, p),
            Self::EndEffector(o) => o.observe(x, p),
        }
    }
}
