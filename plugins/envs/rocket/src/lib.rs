//! `rocket`: the 6-DoF rocket powered landing of the reference code (gimballed thrust).

pub mod features;
pub mod geometry;
pub mod model;
pub mod physics;

pub use features::RocketFeatures;
pub use geometry::RocketGeometry;
pub use model::Rocket;
pub use physics::RocketRapier;

use oclab_core::{BuiltEnv, Environment, Registry, SettingSpec, Settings};
use oclab_env_kit::assembly::{
    assemble, cost_options, family, rigid_observations, specs, Parts, RIGID_SIZES,
};
use oclab_env_kit::rigid_body::quaternion_from_axis_angle;
use std::sync::Arc;

/// Registers the environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(RocketEnv);
}

/// `rocket`: 6-DoF powered landing with a gimbaled thrust vector.
pub struct RocketEnv;

impl Environment for RocketEnv {
    fn name(&self) -> &'static str {
        "rocket"
    }
    fn summary(&self) -> &'static str {
        "6-DoF rocket powered landing (body-frame thrust vector, +x up); states [r, v, q (scalar first), ω]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        cost_options()
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "inertia about body x [kg·m²]",
            "inertia about body y [kg·m²]",
            "inertia about body z [kg·m²]",
            "mass [kg]",
            "rocket length (gimbal at −l/2) [m]",
            "cost weight on ‖r‖²",
            "cost weight on ‖v‖²",
            "cost weight on the tilt of the body axis",
            "cost weight on the side thrust Ty² + Tz²",
            "cost weight on ‖ω‖²",
            "cost weight on ‖T‖² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let mut x0 = vec![0.0; 13];
        x0[..6].copy_from_slice(&[10.0, -8.0, 5.0, -0.5, 0.0, 0.0]);
        x0[6..10].copy_from_slice(&quaternion_from_axis_angle(1.0, [0.0, 1.0, -1.0]));
        let model = Rocket::new();
        let parts = Parts {
            params: specs(&Rocket::PARAMS, &Rocket::DEFAULTS, &help, &RIGID_SIZES),
            x0,
            horizon: 40,
            dt: 0.1,
            geometry: Arc::new(RocketGeometry::default()),
            system: Arc::new(RocketRapier),
            physical: vec![0, 1, 2, 3, 4, 11],
            observations: rigid_observations(&model),
            // Hover: m g along the body axis (the rocket's DDP finds the direct landing from it).
            initial_guess: Some(|p: &[f64]| vec![p[3] * p[11], 0.0, 0.0]),
        };
        assemble(model, parts, options, family(RocketFeatures))
    }
}
