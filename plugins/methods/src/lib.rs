//! oclab's method plugins. Each sees only the [`oclab_core::Task`] interface: a model behind
//! `dyn DynModel`, its parameters, initial states and data.

pub mod planning;

use oclab_core::Registry;

/// Registers every method of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_method(planning::OcSolve::DDP);
    registry.add_method(planning::OcSolve::ILQR);
}
