//! A minimal plugin crate, the template for new ones (see `plugins/README.md`):
//! an environment (`example.point_mass`, a double integrator written once as a generic
//! [`Model`], whose cost may switch weights at a stage) and a method (`example.zero_control`,
//! which rolls out u = 0 and logs the cost).

use oclab_core::trajlog::Channel;
use oclab_core::{
    BuiltEnv, Environment, Method, MethodError, ParamSpec, Registry, RunContext, SettingSpec,
    SettingValue, Settings, Task,
};
use oclab_oc::{Fixed, Model, ModelInfo, Scalar, Stage};
use std::sync::Arc;

/// Adds this crate's plugins to `registry`; the binary calls it once.
pub fn register(registry: &mut Registry) {
    registry.add_env(PointMassEnv);
    registry.add_method(ZeroControl);
}

/// A unit point mass on a line: `ẍ = u / m`, cost `w_x x² + w_v v² + w_u u²`. With a `switch`
/// stage, stages from it on and the final cost weigh x² with `wx_late` (θ's fifth entry)
/// instead: a stage-varying model is one that reads its [`Stage`].
pub struct PointMass {
    info: ModelInfo,
    switch: Option<usize>,
}

impl PointMass {
    /// The weight on x² at stage `t` (`None`: the final cost).
    fn wx<D: Scalar>(&self, t: Option<usize>, p: &[D]) -> D {
        match self.switch {
            Some(k) if t.is_none_or(|t| t >= k) => p[4],
            _ => p[1],
        }
    }
}

impl Model for PointMass {
    type Directions = Fixed<3>;
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        dxdt[0] = x[1];
        dxdt[1] = u[0] / p[0];
    }
    fn stage_cost<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        self.wx(Some(s.index), p) * x[0] * x[0] + p[2] * x[1] * x[1] + p[3] * u[0] * u[0]
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        self.wx(None, p) * x[0] * x[0] + p[2] * x[1] * x[1]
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
    fn options(&self) -> Vec<SettingSpec> {
        vec![SettingSpec::int(
            "switch",
            0,
            "stage from which (and in the final cost) x² is weighed by the parameter wx_late instead of wx (0: never)",
        )]
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let switch = match options.0.get("switch") {
            Some(SettingValue::Int(k)) if *k > 0 => Some(*k as usize),
            _ => None,
        };
        let mut params = vec![
            ParamSpec::new("m", 1.0, "mass [kg]"),
            ParamSpec::new("wx", 1.0, "cost weight on x²"),
            ParamSpec::new("wv", 0.1, "cost weight on v²"),
            ParamSpec::new("wu", 0.01, "cost weight on f²"),
        ];
        if switch.is_some() {
            params.push(ParamSpec::new(
                "wx_late",
                0.1,
                "cost weight on x² from stage `switch` on",
            ));
        }
        let names: Vec<&str> = params.iter().map(|p| p.name.as_str()).collect();
        let model = PointMass {
            info: ModelInfo::new(&["x", "v"], &["f"], &names),
            switch,
        };
        Ok(BuiltEnv::new(
            Arc::new(model),
            params,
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
