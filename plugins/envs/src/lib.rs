//! oclab's environment plugins: the systems of the thesis as differentiable models, one crate
//! each (`plugins/envs/<name>`), built from the shared parts of [`kit`] and registered here
//! together.
//!
//! One crate per environment because each environment's crate instantiates the engine's and
//! the kit's generic code (dual numbers of its own size, every cost family and wrapper) for its
//! model: changing one environment recompiles that crate alone, and the crates compile in
//! parallel.

pub use oclab_env_arm as arm;
pub use oclab_env_cartpole as cartpole;
pub use oclab_env_kit as kit;
pub use oclab_env_lqr as lqr;
pub use oclab_env_pendulum as pendulum;
pub use oclab_env_quadrotor as quadrotor;
pub use oclab_env_rocket as rocket;
pub use oclab_env_squat as squat;

pub use arm::{ArmClosedForm, LinkData, UrdfArm, UrdfArmError};
pub use cartpole::CartPole;
pub use lqr::Lqr;
pub use pendulum::Pendulum;
pub use quadrotor::Quadrotor;
pub use rocket::Rocket;
pub use squat::{Squat, SquatFeatures};

/// Registers every environment.
pub fn register(registry: &mut oclab_core::Registry) {
    pendulum::register(registry);
    cartpole::register(registry);
    arm::register(registry);
    quadrotor::register(registry);
    rocket::register(registry);
    lqr::register(registry);
    squat::register(registry);
}
