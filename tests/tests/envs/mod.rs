//! The environments' own tests: models, cost families, geometry, rapier checks, observations
//! and plugin assembly (`plugins/envs/*`).

mod cartpole;
mod features;
mod geometry;
mod lqr;
mod neural_cost;
mod neural_dynamics;
mod observations;
mod pendulum;
mod physics;
mod plugins;
mod quadrotor;
mod reordered;
mod rocket;
mod squat;
mod urdf_arm;
