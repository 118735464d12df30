//! `squat`: the planar three-segment human of chapter 2's squat experiments (E13, E14).

pub mod geometry;
pub mod model;

pub use geometry::SquatGeometry;
pub use model::{Squat, SquatFeatures};

use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, SettingSpec, Settings};
use oclab_env_kit::assembly::option;
use oclab_env_kit::observations::StateComponents;
use oclab_oc::Model;
use std::sync::Arc;

/// Registers the environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(SquatEnv);
}

/// `squat`: the planar three-segment human of chapter 2's squat experiments (E13, E14).
pub struct SquatEnv;

impl Environment for SquatEnv {
    fn name(&self) -> &'static str {
        "squat"
    }
    fn summary(&self) -> &'static str {
        "planar human (ankle, knee, hip; Winter's anthropometrics) with the joint jerk as control and a weighted-feature cost (thesis §2.6, E13–E14); states [q, dq, ddq]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        vec![SettingSpec::choice(
            "features",
            &SquatFeatures::NAMES,
            "the weighted features: `segmentation` = [Σq̈², Σq⃛², Σ(τq̇/m)²] (Table 2.5, E13) or `prediction` = [Σq̈², Σq⃛², shoulder ẍ² + ÿ², Σ(τq̇/m)²] (Table 2.7, E14); τ from the body's inverse dynamics",
        )]
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let features = SquatFeatures::parse(option(options, "features", "segmentation"))
            .ok_or("unknown features")?;
        let squat = Squat::new(features);
        let mut params: Vec<ParamSpec> = features
            .specs()
            .iter()
            .map(|(name, formula, w)| {
                ParamSpec::new(&format!("w_{name}"), *w, &format!("weight of {formula}"))
            })
            .collect();
        params.extend([
            ParamSpec::new(
                "body_mass",
                Squat::NOMINAL_MASS,
                "body mass [kg] (scales every segment's mass)",
            )
            .positive(),
            ParamSpec::new(
                "body_height",
                Squat::NOMINAL_HEIGHT,
                "body height [m] (scales every segment's length)",
            )
            .positive(),
            ParamSpec::new("g", 9.81, "gravity [m/s²]"),
        ]);
        let squat = Arc::new(squat);
        let joints = StateComponents::leading(squat.info(), 3);
        Ok(
            BuiltEnv::new(squat.clone(), params, Squat::STANDING.to_vec(), 100, 0.01)
                .with_geometry(Arc::new(SquatGeometry { squat }))
                .with_observation("joints", Arc::new(joints)),
        )
    }
}
