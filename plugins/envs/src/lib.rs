//! oclab's environment plugins: the systems of the thesis as differentiable models.

pub mod arm_closed_form;
pub mod cartpole;
pub mod features;
pub mod geometry;
pub mod lqr;
pub mod neural_cost;
pub mod neural_dynamics;
pub mod observations;
pub mod pendulum;
pub mod physics;
pub mod plugins;
pub mod quadrotor;
pub mod reordered;
pub mod rocket;
pub mod squat;
pub mod urdf_arm;
pub use arm_closed_form::ArmClosedForm;
pub use cartpole::CartPole;
pub use lqr::Lqr;
pub use pendulum::Pendulum;
pub use plugins::register;
pub use quadrotor::Quadrotor;
pub use rocket::Rocket;
pub use squat::{Squat, SquatFeatures};
pub use urdf_arm::{LinkData, UrdfArm, UrdfArmError};
