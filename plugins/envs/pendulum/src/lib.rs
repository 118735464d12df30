//! `pendulum`: the rod pendulum of the reference code (swing-up, torque input).

pub mod features;
pub mod geometry;
pub mod model;
pub mod physics;

pub use features::PendulumFeatures;
pub use geometry::PendulumGeometry;
pub use model::Pendulum;
pub use physics::PendulumRapier;

use oclab_core::{BuiltEnv, Environment, Registry, SettingSpec, Settings};
use oclab_env_kit::assembly::{assemble, components, cost_options, family, specs, Parts};
use std::sync::Arc;

/// Registers the environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(PendulumEnv);
}

/// `pendulum`: the rod pendulum of the reference code.
pub struct PendulumEnv;

impl Environment for PendulumEnv {
    fn name(&self) -> &'static str {
        "pendulum"
    }
    fn summary(&self) -> &'static str {
        "inverted pendulum (rod, torque input), swing-up to q = π; states [q, dq]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        cost_options()
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "rod length [m]",
            "rod mass [kg]",
            "viscous damping [N·m·s/rad]",
            "cost weight on (q − π)²",
            "cost weight on dq²",
            "cost weight on u² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let model = Pendulum::new();
        let parts = Parts {
            params: specs(&Pendulum::PARAMS, &Pendulum::DEFAULTS, &help, &["l", "m"]),
            x0: vec![0.0, 0.0],
            horizon: 20,
            dt: 0.1,
            geometry: Arc::new(PendulumGeometry::default()),
            system: Arc::new(PendulumRapier),
            physical: vec![0, 1, 2, 6],
            observations: vec![("angle", components(&model, &["q"]))],
            initial_guess: None,
        };
        assemble(model, parts, options, family(PendulumFeatures))
    }
}
