//! oclab's environment plugins: the systems of the thesis as differentiable models.

pub mod arm_closed_form;
pub mod cartpole;
pub mod pendulum;
pub use arm_closed_form::ArmClosedForm;
pub use cartpole::CartPole;
pub use pendulum::Pendulum;
