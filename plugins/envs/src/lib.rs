//! oclab's environment plugins: the systems of the thesis as differentiable models.

pub mod arm_closed_form;
pub mod cartpole;
pub mod pendulum;
pub mod quadrotor;
pub mod rocket;
pub mod urdf_arm;
pub use arm_closed_form::ArmClosedForm;
pub use cartpole::CartPole;
pub use pendulum::Pendulum;
