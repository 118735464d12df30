//! `lqr`: the two-state discrete linear system of chapter 2 (E1–E4).

pub mod model;

pub use model::{ExtraFeature, Lqr};

use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, SettingSpec, Settings};
use oclab_env_kit::assembly::{option, specs};
use std::sync::Arc;

/// Registers the environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(LqrEnv);
}

/// `lqr`: the two-state linear system of chapter 2 (E1–E4), in discrete time.
pub struct LqrEnv;

impl Environment for LqrEnv {
    fn name(&self) -> &'static str {
        "lqr"
    }
    fn summary(&self) -> &'static str {
        "discrete linear system x⁺ = A x + B u with cost q1 x1² + q2 x2² + r u² (thesis ch. 2, E1–E4); states [x1, x2]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        vec![SettingSpec::choice(
            "extra_feature",
            &ExtraFeature::NAMES,
            "a candidate feature beside [x1², x2², u²] with its own weight (true value 0; thesis E2, Fig. 2.3): `u3` (u³, weight w_u3, irrelevant) or `2u2` (2u², weight w_2u2, dependent on u²)",
        )]
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let extra = ExtraFeature::parse(option(options, "extra_feature", "none"))
            .ok_or("unknown extra_feature")?;
        let help = [
            "A[1,1]",
            "A[1,2]",
            "A[2,1]",
            "A[2,2]",
            "B[1]",
            "B[2]",
            "cost weight on x1² (ω1)",
            "cost weight on x2² (ω2)",
            "cost weight on u² (ω3)",
        ];
        let mut params = specs(&Lqr::PARAMS, &Lqr::DEFAULTS, &help, &[]);
        if let Some(name) = extra.param() {
            params.push(ParamSpec::new(
                name,
                0.0,
                "weight of the extra candidate feature (irrelevant: true value 0)",
            ));
        }
        // Discrete time: dt only labels the log's time axis (one unit per step).
        Ok(BuiltEnv::new(
            Arc::new(Lqr::with_extra_feature(extra)),
            params,
            Lqr::X0.to_vec(),
            Lqr::HORIZON,
            1.0,
        ))
    }
}
