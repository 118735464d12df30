//! `cartpole`: the cart-pole of the reference code (swing-up, force on the cart).

pub mod features;
pub mod geometry;
pub mod model;
pub mod physics;

pub use features::CartPoleFeatures;
pub use geometry::CartPoleGeometry;
pub use model::CartPole;
pub use physics::CartPoleRapier;

use oclab_core::{BuiltEnv, Environment, Registry, SettingSpec, Settings};
use oclab_env_kit::assembly::{assemble, components, cost_options, family, specs, Parts};
use std::sync::Arc;

/// Registers the environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(CartPoleEnv);
}

/// `cartpole`: cart on a rail with a pole, force input.
pub struct CartPoleEnv;

impl Environment for CartPoleEnv {
    fn name(&self) -> &'static str {
        "cartpole"
    }
    fn summary(&self) -> &'static str {
        "cart-pole (force on the cart), swing-up to q = π; states [x, q, dx, dq]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        cost_options()
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "cart mass [kg]",
            "pole mass [kg]",
            "pole length [m]",
            "cost weight on x²",
            "cost weight on (q − π)²",
            "cost weight on dx²",
            "cost weight on dq²",
            "cost weight on u² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let model = CartPole::new();
        let parts = Parts {
            params: specs(
                &CartPole::PARAMS,
                &CartPole::DEFAULTS,
                &help,
                &["mc", "mp", "l"],
            ),
            x0: vec![0.0; 4],
            horizon: 30,
            dt: 0.1,
            geometry: Arc::new(CartPoleGeometry::default()),
            system: Arc::new(CartPoleRapier),
            physical: vec![0, 1, 2, 8],
            observations: vec![
                ("angle", components(&model, &["q"])),
                ("configuration", components(&model, &["x", "q"])),
            ],
            initial_guess: None,
        };
        assemble(model, parts, options, family(CartPoleFeatures))
    }
}
