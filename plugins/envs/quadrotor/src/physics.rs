//! The quadrotor in rapier: a free rigid body under the rotors' thrust and torques (how:
//! [`oclab_env_kit::physics`]).

use oclab_env_kit::physics::{FreeBody, RapierModel};

/// The quadrotor's rapier model (θ as [`crate::Quadrotor::PARAMS`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct QuadrotorRapier;

impl RapierModel for QuadrotorRapier {
    fn params(&self) -> usize {
        crate::Quadrotor::PARAMS.len()
    }
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        p: &[f64],
        dt: f64,
        max_step: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        let (half_l, c) = (p[4] / 2.0, p[5]);
        let body = FreeBody {
            mass: p[3],
            inertia: [p[0], p[1], p[2]],
            gravity: [0.0, 0.0, -p[11]],
        };
        body.simulate(x0, controls, (4, dt, max_step), &|t| {
            (
                [0.0, 0.0, t[0] + t[1] + t[2] + t[3]],
                [
                    (t[3] - t[1]) * half_l,
                    (t[2] - t[0]) * half_l,
                    (t[0] - t[1] + t[2] - t[3]) * c,
                ],
            )
        })
    }
}
