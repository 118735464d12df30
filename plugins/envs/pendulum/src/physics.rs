//! The pendulum in rapier (how: [`oclab_env_kit::physics`]).

use oclab_env_kit::physics::{Chain, ChainLink, JointKind, RapierModel, EYE};

/// The rod of the pendulum, hinged at the origin about −y (see [`crate::geometry`]).
fn pendulum_chain(p: &[f64]) -> Chain {
    let (l, m, d, g) = (p[0], p[1], p[2], p[6]);
    let across = m * l * l / 12.0;
    Chain {
        links: vec![ChainLink {
            kind: JointKind::Revolute,
            origin: [0.0; 3],
            origin_rot: EYE,
            axis: [0.0, -1.0, 0.0],
            mass: m,
            com: [0.0, 0.0, -l / 2.0],
            inertia: [[across, 0.0, 0.0], [0.0, across, 0.0], [0.0, 0.0, 0.0]],
            gravity_scale: 2.0,
            damping: d,
        }],
        gravity: [0.0, 0.0, -g],
    }
}

/// The pendulum's rapier model (θ as [`crate::Pendulum::PARAMS`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct PendulumRapier;

impl RapierModel for PendulumRapier {
    fn params(&self) -> usize {
        crate::Pendulum::PARAMS.len()
    }
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        p: &[f64],
        dt: f64,
        max_step: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        pendulum_chain(p).simulate(x0, controls, dt, max_step)
    }
}
