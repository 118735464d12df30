//! A minimal plugin crate, the template for new ones (see `plugins/README.md`):
//! an environment (`example.point_mass`, a double integrator written once as a generic
//! [`Model`]) and a method (`example.zero_control`, which rolls out u = 0 and logs the cost).

use oclab_core::trajlog::Channel;
use oclab_core::{
    BuiltEnv, Environment, Method, MethodError, ParamSpec, Registry, RunContext, SettingSpec,
    Settings, Task,
};
use oclab_oc::{Fixed, Model, ModelInfo, Scalar};
use std::sync::Arc;

/// Adds this crate's plugins to `registry`; the binary calls it once.
pub fn register(registry: &mut Registry) {
    registry.add_env(PointMassEnv);
    registry.add_method(ZeroControl);
}

/// A unit point mass on a line: `ẍ = u / m`, cost `w_x x² + w_v v² + w_u u²`.
pub struct PointMass {
    info: ModelInfo,
}

impl Model for PointMass {
    type Directions = Fixed<3>;
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        dxdt[0] = x[1];
        dxdt[1] = u[0] / p[0];
    }
    fn stage_cost<D: Scalar>(&self, x: &[D], u: &[D], p: &[D]) -> D {
        self.final_cost(x, p) + p[3] * u[0] * u[0]
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        p[1] * x[0] * x[0] + p[2] * x[1] * x[1]
    }
}

struct PointMassEnv;

impl Environment for PointMassEnv {
    fn name(&self) -> &'static str {
        "example.point_mass"
    }
    fn summary(&self) -> &'static str {
        "example plugin: a point mass on a line (double integrator); states [x, v]"
    }
    fn build(&self, _: &Settings) -> Result<BuiltEnv, String> {
        Ok(BuiltEnv::new(
            Arc::new(PointMass {
                info: ModelInfo::new(&["x", "v"], &["f"], &["m", "wx", "wv", "wu"]),
            }),
            vec![
                ParamSpec::new("m", 1.0, "mass [kg]"),
                ParamSpec::new("wx", 1.0, "cost weight on x²"),
                ParamSpec::new("wv", 0.1, "cost weight on v²"),
                ParamSpec::new("wu", 0.01, "cost weight on f²"),
            ],
            vec![1.0, 0.0],
            20,
            0.1,
        ))
    }
}

struct ZeroControl;

impl Method for ZeroControl {
    fn name(&self) -> &'static str {
        "example.zero_control"
    }
    fn summary(&self) -> &'static str {
        "example plugin: roll out zero controls and log the cost (a do-nothing baseline)"
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![SettingSpec::float(
            "scale",
            0.0,
            "apply this constant control instead of zero",
        )]
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let mut total = 0.0;
        for (i, x0) in task.x0.iter().enumerate() {
            let problem = task.problem(x0, &task.params)?;
            let mut controls = problem.zero_controls();
            controls
                .iter_mut()
                .for_each(|u| u.fill(settings.float("scale")));
            let traj = problem.rollout(&controls)?;
            let cost = problem.cost(&traj);
            ctx.trajectory(Channel::Final, i as u64, &traj, None, Some(cost), None)?;
            total += cost;
        }
        ctx.metric("cost", 0, total)
    }
}
