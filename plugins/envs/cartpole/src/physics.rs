//! The cart-pole in rapier (how: [`oclab_env_kit::physics`]).

use oclab_env_kit::physics::{Chain, ChainLink, JointKind, RapierModel, EYE};

/// The cart on a prismatic joint along x, the point-mass pole on a revolute joint about −y.
fn cartpole_chain(p: &[f64]) -> Chain {
    let (mc, mp, l, g) = (p[0], p[1], p[2], p[8]);
    let zero = [[0.0; 3]; 3];
    Chain {
        links: vec![
            ChainLink {
                kind: JointKind::Prismatic,
                origin: [0.0; 3],
                origin_rot: EYE,
                axis: [1.0, 0.0, 0.0],
                mass: mc,
                com: [0.0; 3],
                inertia: zero,
                gravity_scale: 1.0,
                damping: 0.0,
            },
            ChainLink {
                kind: JointKind::Revolute,
                origin: [0.0; 3],
                origin_rot: EYE,
                axis: [0.0, -1.0, 0.0],
                mass: mp,
                com: [0.0, 0.0, -l],
                inertia: zero,
                gravity_scale: 1.0,
                damping: 0.0,
            },
        ],
        gravity: [0.0, 0.0, -g],
    }
}

/// The cart-pole's rapier model (θ as [`crate::CartPole::PARAMS`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct CartPoleRapier;

impl RapierModel for CartPoleRapier {
    fn params(&self) -> usize {
        crate::CartPole::PARAMS.len()
    }
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        p: &[f64],
        dt: f64,
        max_step: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        // The force drives the cart's joint only; the pole's is passive.
        if let Some((k, u)) = controls.iter().enumerate().find(|(_, u)| u.len() != 1) {
            return Err(format!("control {k} has {} entries, expected 1", u.len()));
        }
        let forces: Vec<Vec<f64>> = controls.iter().map(|u| vec![u[0], 0.0]).collect();
        cartpole_chain(p).simulate(x0, &forces, dt, max_step)
    }
}
