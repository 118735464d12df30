//! oclab's optimal-control engine: differentiable models written once over num-dual scalars,
//! a DDP/iLQR solver that certifies its answers with Pontryagin's conditions, and the
//! auxiliary control system that differentiates optimal trajectories with respect to θ.
//!
//! The engine knows nothing of manifests, stores or plugins: it takes a [`Problem`] built on
//! any [`DynModel`] and returns trajectories, costates and sensitivities.

#[cfg(test)]
mod alloc_tests;
pub mod aux;
pub mod ddp;
pub mod derivs;
pub mod discretize;
#[cfg(test)]
mod dyn_model_tests;
pub mod error;
pub mod finite_diff;
pub mod fixed_end;
pub mod kkt;
pub mod model;
pub mod observation;
pub mod pattern;
pub mod pmp;
pub mod policy;
pub mod problem;
pub mod warp;

pub use aux::{
    closed_loop_sensitivity, optimal_sensitivity, rollout_sensitivity, AuxiliarySystem,
    PolicyRollout, RiccatiWorkspace, Sensitivity,
};
pub use ddp::{
    solve, solve_for_sensitivity, solve_for_sensitivity_near, solve_observed, BestIterate,
    Curvature, DdpOptions, Hessian, Iterate, Solution, Solved, NEAR_ITERATIONS,
};
pub use derivs::{
    DynModel, ExpansionOrder, FinalDerivs, ParamBlocks, StageDerivs, StageExpansion, StageJacobian,
};
pub use discretize::{Discretization, Integrator};
pub use error::{OcError, OcResult};
pub use fixed_end::{solve_fixed_end, FixedEndOptions, FixedEndSolution};
pub use model::{Model, ModelInfo, Scalar, Stage};
pub use observation::{DynObservation, Observation, ObservationJacobian};
pub use pmp::{costates, Costates};
pub use policy::{DynPolicy, Policy, PolicyJacobian};
pub use problem::{ControlBounds, Problem, Trajectory};
pub use warp::{TimeWarp, Warped};
