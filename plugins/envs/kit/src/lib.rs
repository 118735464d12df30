//! What oclab's environment plugins are built from: the cost families every environment offers
//! (weighted features, a neural objective), neural dynamics and state re-ordering as model
//! wrappers, observation maps, the rapier physics checks, geometry helpers, rigid-body
//! kinematics, and the assembly of a model and its parts into a plugin's [`oclab_core::BuiltEnv`].
//!
//! Everything here is generic over the model or the system; each environment's crate
//! (`oclab-env-pendulum`, …) instantiates it for its own model, so that changing one
//! environment compiles that environment alone.

pub mod assembly;
pub mod features;
pub mod geometry;
pub mod neural_cost;
pub mod neural_dynamics;
pub mod observations;
pub mod physics;
pub mod reordered;
pub mod rigid_body;
