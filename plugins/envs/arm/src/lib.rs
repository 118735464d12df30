//! `arm`: a serial revolute arm from a URDF (by default the thesis's two-link arm), its dynamics by
//! recursive Newton–Euler and the composite rigid body algorithm over num-dual.

pub mod arm_closed_form;
pub mod features;
pub mod geometry;
pub mod observations;
pub mod physics;
mod planar;
pub mod urdf_arm;

pub use arm_closed_form::ArmClosedForm;
pub use features::{ArmFamily, ArmFeatures};
pub use geometry::ArmGeometry;
pub use observations::{ArmObservation, EndEffector};
pub use physics::ArmRapier;
pub use urdf_arm::{LinkData, UrdfArm, UrdfArmError};

use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, SettingSpec, Settings};
use oclab_env_kit::assembly::{assemble, cost_options_with, option, sized, Parts};
use oclab_env_kit::observations::StateComponents;
use oclab_env_kit::reordered::Order;
use oclab_oc::Model;
use std::f64::consts::FRAC_PI_2;
use std::path::Path;
use std::sync::Arc;

/// Registers the environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(ArmEnv);
}

/// `arm`: a serial revolute chain from a URDF (by default the two-link arm of the thesis).
pub struct ArmEnv;

impl Environment for ArmEnv {
    fn name(&self) -> &'static str {
        "arm"
    }
    fn summary(&self) -> &'static str {
        "serial revolute arm from a URDF (default: the thesis's two-link arm), joint torques, reach q1 = π/2"
    }
    fn options(&self) -> Vec<SettingSpec> {
        let mut options = vec![
            SettingSpec::text("urdf", "", "URDF of a serial revolute chain (relative to the manifest); empty: plugins/envs/arm/assets/two_link_arm.urdf"),
            SettingSpec::choice("gravity_axis", &["-y", "-z"], "world direction of gravity: -y (arm in a vertical x–y plane, as in the thesis) or -z (ROS convention)"),
            SettingSpec::choice("state_order", &["joints_first", "interleaved"], "state vector order: `joints_first` [q1 … qk, dq1 … dqk] or `interleaved` [q1, dq1, q2, dq2, …] (thesis §2.4's); x0, goals and data follow it"),
            SettingSpec::choice("inertia", &["rod", "appendix_a2"], "the bundled two-link arm's link inertia: `rod` (thin rods, m l²/12 about the centre of mass, the chapter-3 reference code's) or `appendix_a2` (0.5 kg·m², thesis Appendix A.2 as chapter 2 uses it); with `urdf` set, the file's"),
        ];
        options.extend(cost_options_with(
            ArmFamily::NAMES,
            "with cost = \"features\": `distance` (the weighted distances as features), `poly` (q², q per joint and ‖τ‖², thesis ch. 4–5), and chapter 2's for two joints: `torque` = [τ1², τ2², τ1τ2] (eq. 2.66), `torque2` = [τ1², τ2²] (E10's union features), `torque5` … `torque12` (the first 5, 7, 9 or 12 monomials of the candidate pool of eq. 2.68, Table 2.2; true weights 0 beyond the third), `regulation` = [τ1² + τ2², (q1 − π/2)², q2², dq1² + dq2²] (eq. 2.106, E11)",
        ));
        options
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let arm = match (option(options, "urdf", ""), option(options, "inertia", "rod")) {
            ("", "appendix_a2") => UrdfArm::two_link_appendix_a2(),
            ("", _) => UrdfArm::two_link_default(),
            (path, "rod") => UrdfArm::from_file(Path::new(path)).map_err(|e| e.to_string())?,
            (_, inertia) => {
                return Err(format!(
                    "inertia = \"{inertia}\" chooses between the bundled two-link arms: with `urdf` set the inertia is the file's (remove one of the two options)"
                ))
            }
        };
        let arm = match option(options, "gravity_axis", "-y") {
            "-z" => arm.with_gravity_direction(UrdfArm::GRAVITY_ROS),
            _ => arm,
        };
        let k = arm.dof();
        let defaults = arm.defaults().to_vec();
        let names = arm.info().params.clone();
        let help = |name: &str| -> String {
            let (kind, idx) = name.split_at(
                name.find(|c: char| c.is_ascii_digit())
                    .unwrap_or(name.len()),
            );
            match kind {
                "l" => format!("link {idx} length [m] (scales the URDF link)"),
                "m" => format!("link {idx} mass [kg] (scales the URDF inertia)"),
                "wq" => format!("cost weight on (q{idx} − goal)²"),
                "wdq" => format!("cost weight on dq{idx}²"),
                "wu" => "cost weight on ‖τ‖² (fixed in imitation)".into(),
                "g" => "gravity [m/s²] (0: horizontal, as in chapter 3)".into(),
                _ => String::new(),
            }
        };
        // Link lengths l<i> and masses m<i> are physical sizes.
        let size = |n: &str| {
            n.len() > 1
                && matches!(&n[..1], "l" | "m")
                && n[1..].chars().all(|c| c.is_ascii_digit())
        };
        let params = names
            .iter()
            .zip(&defaults)
            .map(|(n, d)| sized(ParamSpec::new(n, *d, &help(n)), size(n)))
            .collect();
        let mut x0 = vec![0.0; 2 * k];
        x0[0] = -FRAC_PI_2;
        let shared = Arc::new(arm.clone());
        let mut physical: Vec<usize> = (0..2 * k).collect();
        physical.push(4 * k + 1);
        let parts = Parts {
            params,
            x0,
            horizon: 35,
            dt: 0.1,
            geometry: Arc::new(ArmGeometry::new(shared.clone())),
            system: Arc::new(ArmRapier(shared.clone())),
            physical,
            observations: vec![
                (
                    "joints",
                    ArmObservation::State(StateComponents::leading(arm.info(), k)),
                ),
                (
                    "end_effector",
                    ArmObservation::EndEffector(EndEffector { arm: shared }),
                ),
            ],
            initial_guess: None,
        };
        let env = assemble(arm, parts, options, |name: &str| {
            let family = ArmFamily::parse(name).ok_or_else(|| {
                format!(
                    "unknown feature set `{name}` (allowed: {})",
                    ArmFamily::NAMES.join(", ")
                )
            })?;
            if !family.fits(k) {
                return Err(format!(
                    "the feature set `{name}` is chapter 2's, for the two-link arm: this arm has {k} joints"
                ));
            }
            Ok(ArmFeatures { family, joints: k })
        })?;
        Ok(match option(options, "state_order", "joints_first") {
            "interleaved" => Order::interleaved(k).apply(env),
            _ => env,
        })
    }
}
