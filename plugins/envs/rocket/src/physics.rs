//! The rocket in rapier: a free rigid body under the gimballed thrust (how:
//! [`oclab_env_kit::physics`]).

use oclab_env_kit::physics::{FreeBody, RapierModel};

/// The rocket's rapier model (θ as [`crate::Rocket::PARAMS`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct RocketRapier;

impl RapierModel for RocketRapier {
    fn params(&self) -> usize {
        crate::Rocket::PARAMS.len()
    }
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        p: &[f64],
        dt: f64,
        max_step: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        let half_l = p[4] / 2.0;
        let body = FreeBody {
            mass: p[3],
            inertia: [p[0], p[1], p[2]],
            gravity: [-p[11], 0.0, 0.0],
        };
        // r_T × T with the gimbal at r_T = [−l/2, 0, 0].
        body.simulate(x0, controls, (3, dt, max_step), &|t| {
            ([t[0], t[1], t[2]], [0.0, half_l * t[2], -half_l * t[1]])
        })
    }
}
