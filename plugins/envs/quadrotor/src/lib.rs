//! `quadrotor`: the 6-DoF quadrotor of the reference code (four rotor thrusts).

pub mod features;
pub mod geometry;
pub mod model;
pub mod physics;

pub use features::QuadrotorFeatures;
pub use geometry::QuadrotorGeometry;
pub use model::Quadrotor;
pub use physics::QuadrotorRapier;

use oclab_core::{BuiltEnv, Environment, Registry, SettingSpec, SettingValue, Settings};
use oclab_env_kit::assembly::{
    assemble, cost_options, family, option, rigid_observations, specs, Parts, RIGID_SIZES,
};
use std::sync::Arc;

/// Registers the environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(QuadrotorEnv);
}

/// `quadrotor`: the 6-DoF quadrotor with four rotor thrusts.
pub struct QuadrotorEnv;

impl Environment for QuadrotorEnv {
    fn name(&self) -> &'static str {
        "quadrotor"
    }
    fn summary(&self) -> &'static str {
        "6-DoF quadrotor (4 rotor thrusts), fly to the origin level; states [r, v, q (scalar first), ω]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        let mut options = cost_options();
        options.extend([
            SettingSpec::list(
                "goal",
                "with cost = \"features\": the landing point r_g = [x, y, z] the features measure ‖r − r_g‖² from (empty: the origin; the thesis's gate course lands at [8, 8, 0])",
            ),
            SettingSpec::choice(
                "weights",
                &["blocks", "per_axis"],
                "with cost = \"weights\": `blocks` (wr, wv, wq, ww: one per block of the state) or `per_axis` (wr_x … ww_z: one per axis of r, v and ω, and wq; thesis eq. 4.43)",
            ),
            SettingSpec::float(
                "square_factor",
                1.0,
                "with features = \"poly\": the factor on rx², ry², rz² (the thesis code's ½)",
            ),
        ]);
        options
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "inertia about body x [kg·m²]",
            "inertia about body y [kg·m²]",
            "inertia about body z [kg·m²]",
            "mass [kg]",
            "wing length (rotor to rotor) [m]",
            "yaw torque per unit thrust [m]",
            "cost weight on ‖r‖²",
            "cost weight on ‖v‖²",
            "cost weight on the attitude error tr(I − R_gᵀR)",
            "cost weight on ‖ω‖²",
            "cost weight on ‖T‖² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let axis_help = [
            "cost weight on ry²",
            "cost weight on rz²",
            "cost weight on vy²",
            "cost weight on vz²",
            "cost weight on ωy²",
            "cost weight on ωz²",
        ];
        let per_axis = option(options, "weights", "blocks") == "per_axis";
        let (model, names, defaults, help): (_, &[&str], &[f64], Vec<&str>) = match per_axis {
            true => {
                let mut help = help.to_vec();
                help[6] = "cost weight on rx²";
                help[7] = "cost weight on vx²";
                help[9] = "cost weight on ωx²";
                help.extend(axis_help);
                (
                    Quadrotor::per_axis(),
                    &Quadrotor::PER_AXIS,
                    &Quadrotor::PER_AXIS_DEFAULTS,
                    help,
                )
            }
            false => (
                Quadrotor::new(),
                &Quadrotor::PARAMS,
                &Quadrotor::DEFAULTS,
                help.to_vec(),
            ),
        };
        let mut x0 = vec![0.0; 13];
        x0[..3].copy_from_slice(&[-8.0, -6.0, 9.0]);
        x0[6] = 1.0;
        let parts = Parts {
            params: specs(names, defaults, &help, &RIGID_SIZES),
            x0,
            horizon: 35,
            dt: 0.1,
            geometry: Arc::new(QuadrotorGeometry::default()),
            system: Arc::new(QuadrotorRapier),
            physical: vec![0, 1, 2, 3, 4, 5, 11],
            observations: rigid_observations(&model),
            // Hover: each rotor carries a quarter of m g.
            initial_guess: Some(|p: &[f64]| vec![p[3] * p[11] / 4.0; 4]),
        };
        let square_factor = match options.0.get("square_factor") {
            Some(SettingValue::Float(s)) => *s,
            Some(SettingValue::Int(s)) => *s as f64,
            _ => 1.0,
        };
        let goal = match options.0.get("goal") {
            Some(SettingValue::FloatList(g)) if !g.is_empty() => g.as_slice(),
            _ => &[0.0; 3],
        };
        let goal: [f64; 3] = goal.try_into().map_err(|_| {
            format!(
                "option `goal` needs three numbers [x, y, z], got {}",
                goal.len()
            )
        })?;
        assemble(
            model,
            parts,
            options,
            family(move |family| QuadrotorFeatures {
                family,
                goal,
                square_factor,
            }),
        )
    }
}
