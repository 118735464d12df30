//! The environment plugins: each wraps a model with its reference set-up and parameter docs.

use crate::quadrotor::quaternion_from_axis_angle;
use crate::{CartPole, Pendulum, Quadrotor, Rocket, UrdfArm};
use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, SettingSpec, Settings};
use oclab_oc::DynModel;
use std::f64::consts::FRAC_PI_2;
use std::path::Path;
use std::sync::Arc;

/// Registers every environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(PendulumEnv);
    registry.add_env(CartPoleEnv);
    registry.add_env(ArmEnv);
    registry.add_env(QuadrotorEnv);
    registry.add_env(RocketEnv);
}

fn specs(names: &[&str], defaults: &[f64], help: &[&str]) -> Vec<ParamSpec> {
    names
        .iter()
        .zip(defaults)
        .zip(help)
        .map(|((n, d), h)| ParamSpec::new(n, *d, h))
        .collect()
}

/// `pendulum`: the rod pendulum of the reference code.
struct PendulumEnv;

impl Environment for PendulumEnv {
    fn name(&self) -> &'static str {
        "pendulum"
    }
    fn summary(&self) -> &'static str {
        "inverted pendulum (rod, torque input), swing-up to q = π; states [q, dq]"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "rod length [m]",
            "rod mass [kg]",
            "viscous damping [N·m·s/rad]",
            "cost weight on (q − π)²",
            "cost weight on dq²",
            "cost weight on u² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        Ok(BuiltEnv::new(
            Arc::new(Pendulum::new()),
            specs(&Pendulum::PARAMS, &Pendulum::DEFAULTS, &help),
            vec![0.0, 0.0],
            20,
            0.1,
        ))
    }
}

/// `cartpole`: cart on a rail with a pole, force input.
struct CartPoleEnv;

impl Environment for CartPoleEnv {
    fn name(&self) -> &'static str {
        "cartpole"
    }
    fn summary(&self) -> &'static str {
        "cart-pole (force on the cart), swing-up to q = π; states [x, q, dx, dq]"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "cart mass [kg]",
            "pole mass [kg]",
            "pole length [m]",
            "cost weight on x²",
            "cost weight on (q − π)²",
            "cost weight on dx²",
            "cost weight on dq²",
            "cost weight on u² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        Ok(BuiltEnv::new(
            Arc::new(CartPole::new()),
            specs(&CartPole::PARAMS, &CartPole::DEFAULTS, &help),
            vec![0.0; 4],
            30,
            0.1,
        ))
    }
}

/// `arm`: a serial revolute chain from a URDF (by default the two-link arm of the thesis).
struct ArmEnv;

impl Environment for ArmEnv {
    fn name(&self) -> &'static str {
        "arm"
    }
    fn summary(&self) -> &'static str {
        "serial revolute arm from a URDF (default: the thesis's two-link arm), joint torques, reach q1 = π/2"
    }
    fn options(&self) -> Vec<SettingSpec> {
        vec![
            SettingSpec::text("urdf", "", "URDF of a serial revolute chain (relative to the manifest); empty: plugins/envs/assets/two_link_arm.urdf"),
            SettingSpec::choice("gravity_axis", &["-y", "-z"], "world direction of gravity: -y (arm in a vertical x–y plane, as in the thesis) or -z (ROS convention)"),
        ]
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let arm = match options.text("urdf") {
            "" => UrdfArm::two_link_default(),
            path => UrdfArm::from_file(Path::new(path)).map_err(|e| e.to_string())?,
        };
        let arm = match options.text("gravity_axis") {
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
        let params = names
            .iter()
            .zip(&defaults)
            .map(|(n, d)| ParamSpec::new(n, *d, &help(n)))
            .collect();
        let mut x0 = vec![0.0; 2 * k];
        x0[0] = -FRAC_PI_2;
        Ok(BuiltEnv::new(Arc::new(arm), params, x0, 35, 0.1))
    }
}

/// `quadrotor`: the 6-DoF quadrotor with four rotor thrusts.
struct QuadrotorEnv;

impl Environment for QuadrotorEnv {
    fn name(&self) -> &'static str {
        "quadrotor"
    }
    fn summary(&self) -> &'static str {
        "6-DoF quadrotor (4 rotor thrusts), fly to the origin level; states [r, v, q (scalar first), ω]"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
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
        let mut x0 = vec![0.0; 13];
        x0[..3].copy_from_slice(&[-8.0, -6.0, 9.0]);
        x0[6] = 1.0;
        Ok(BuiltEnv::new(
            Arc::new(Quadrotor::new()),
            specs(&Quadrotor::PARAMS, &Quadrotor::DEFAULTS, &help),
            x0,
            35,
            0.1,
        ))
    }
}

/// `rocket`: 6-DoF powered landing with a gimbaled thrust vector.
struct RocketEnv;

impl Environment for RocketEnv {
    fn name(&self) -> &'static str {
        "rocket"
    }
    fn summary(&self) -> &'static str {
        "6-DoF rocket powered landing (body-frame thrust vector, +x up); states [r, v, q (scalar first), ω]"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "inertia about body x [kg·m²]",
            "inertia about body y [kg·m²]",
            "inertia about body z [kg·m²]",
            "mass [kg]",
            "rocket length (gimbal at −l/2) [m]",
            "cost weight on ‖r‖²",
            "cost weight on ‖v‖²",
            "cost weight on the tilt of the body axis",
            "cost weight on the side thrust Ty² + Tz²",
            "cost weight on ‖ω‖²",
            "cost weight on ‖T‖² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let mut x0 = vec![0.0; 13];
        x0[..6].copy_from_slice(&[10.0, -8.0, 5.0, -0.5, 0.0, 0.0]);
        x0[6..10].copy_from_slice(&quaternion_from_axis_angle(1.0, [0.0, 1.0, -1.0]));
        Ok(BuiltEnv::new(
            Arc::new(Rocket::new()),
            specs(&Rocket::PARAMS, &Rocket::DEFAULTS, &help),
            x0,
            40,
            0.1,
        ))
    }
}
