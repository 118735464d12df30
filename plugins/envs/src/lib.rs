//! oclab's environment plugins: the systems of the thesis as differentiable models.

pub mod pendulum;
pub use pendulum::Pendulum;
