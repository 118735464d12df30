//! All cross-crate tests, one binary (builds are slow; one link is cheaper than many).

mod baselines;
mod compare;
mod corrections;
mod engine_errors;
mod environments;
mod envs;
mod fixed_end;
/// The fuzz targets' checks (fuzz/src), replayed on their kept corpus.
#[path = "../../fuzz/src/lib.rs"]
mod fuzz_checks;
#[path = "../../fuzz/src/plugins.rs"]
mod fuzz_plugin_checks;
mod harness;
mod ioc;
mod pdp;
mod platform;
mod reference_optima;
mod sensitivities;
mod sparse_demos;
