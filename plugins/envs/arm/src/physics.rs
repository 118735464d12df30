//! The arm in rapier: a multibody built from the URDF data the RNEA uses (how:
//! [`oclab_env_kit::physics`]).

use crate::UrdfArm;
use oclab_env_kit::physics::{Chain, ChainLink, JointKind, RapierModel};
use std::sync::Arc;

/// The arm's chain from its URDF data at θ.
fn arm_chain(arm: &UrdfArm, p: &[f64]) -> Chain {
    Chain {
        links: arm
            .links_at(p)
            .into_iter()
            .map(|l| ChainLink {
                kind: JointKind::Revolute,
                origin: l.origin_xyz,
                origin_rot: l.origin_rot,
                axis: l.axis,
                mass: l.mass,
                com: l.com,
                inertia: l.inertia,
                gravity_scale: 1.0,
                damping: 0.0,
            })
            .collect(),
        gravity: arm.gravity_vector(p),
    }
}

/// The arm's rapier model (θ as its [`UrdfArm`]).
#[derive(Clone, Debug)]
pub struct ArmRapier(pub Arc<UrdfArm>);

impl RapierModel for ArmRapier {
    fn params(&self) -> usize {
        self.0.defaults().len()
    }
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        p: &[f64],
        dt: f64,
        max_step: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        arm_chain(&self.0, p).simulate(x0, controls, dt, max_step)
    }
}
