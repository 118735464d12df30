//! All cross-crate tests, one binary (builds are slow; one link is cheaper than many).

mod baselines;
mod compare;
mod corrections;
mod engine_errors;
mod environments;
mod fixed_end;
mod harness;
mod ioc;
mod pdp;
mod platform;
mod reference_optima;
mod sensitivities;
mod sparse_demos;
