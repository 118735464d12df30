//! All cross-crate tests, one binary (builds are slow; one link is cheaper than many).

mod compare;
mod engine_errors;
mod platform;
mod reference_optima;
mod sensitivities;
