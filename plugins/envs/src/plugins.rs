//! The environment plugins: each wraps a model with its reference set-up and parameter docs.

use crate::{ArmClosedForm, CartPole, Pendulum};
use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, Settings};
use std::f64::consts::FRAC_PI_2;
use std::sync::Arc;

/// Registers every environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(PendulumEnv);
    registry.add_env(CartPoleEnv);
    registry.add_env(ArmEnv);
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
        Ok(BuiltEnv {
            model: Arc::new(Pendulum::new()),
            params: specs(&Pendulum::PARAMS, &Pendulum::DEFAULTS, &help),
            x0: vec![0.0, 0.0],
            horizon: 20,
            dt: 0.1,
        })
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
        Ok(BuiltEnv {
            model: Arc::new(CartPole::new()),
            params: specs(&CartPole::PARAMS, &CartPole::DEFAULTS, &help),
            x0: vec![0.0; 4],
            horizon: 30,
            dt: 0.1,
        })
    }
}

/// `arm`: the two-link arm.
struct ArmEnv;

impl Environment for ArmEnv {
    fn name(&self) -> &'static str {
        "arm"
    }
    fn summary(&self) -> &'static str {
        "two-link planar arm (joint torques), reach q = [π/2, 0]; states [q1, q2, dq1, dq2]"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "link 1 length [m]",
            "link 1 mass [kg]",
            "link 2 length [m]",
            "link 2 mass [kg]",
            "cost weight on (q1 − π/2)²",
            "cost weight on q2²",
            "cost weight on dq1²",
            "cost weight on dq2²",
            "cost weight on ‖τ‖² (fixed in imitation)",
            "gravity in the arm's plane [m/s²] (0: horizontal, as in chapter 3)",
        ];
        Ok(BuiltEnv {
            model: Arc::new(ArmClosedForm::new()),
            params: specs(&ArmClosedForm::PARAMS, &ArmClosedForm::DEFAULTS, &help),
            x0: vec![-FRAC_PI_2, 0.0, 0.0, 0.0],
            horizon: 35,
            dt: 0.1,
        })
    }
}
