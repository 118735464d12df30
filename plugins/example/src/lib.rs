//! A minimal plugin crate, the template for new ones (see `plugins/README.md`):
//! an environment (`example.point_mass`, a double integrator written once as a generic
//! [`Model`], whose cost may switch weights at a stage), a method (`example.zero_control`,
//! which rolls out u = 0 and logs the cost) and a learner on the platform's learning loop
//! (`example.gauss_newton_sysid`, a closed-form step that ends the loop when it has converged).

use nalgebra::{DMatrix, DVector};
use oclab_core::learning::{learn, Evaluation, Iteration, Plan, Stepped};
use oclab_core::trajlog::Channel;
use oclab_core::{
    BuiltEnv, Environment, Method, MethodError, ParamSpec, Registry, RunContext, SettingSpec,
    SettingValue, Settings, Task,
};
use oclab_oc::{Model, ModelInfo, Scalar, Stage};
use std::sync::Arc;

/// Adds this crate's plugins to `registry`; the binary calls it once.
pub fn register(registry: &mut Registry) {
    registry.add_env(PointMassEnv);
    registry.add_method(ZeroControl);
    registry.add_method(GaussNewtonSysId);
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
    // n + m = 2 + 1 for every point mass: differentiated with 3-direction vector duals.
    const DIRECTIONS: Option<usize> = Some(3);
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

/// Gauss–Newton system identification on one-step residuals, for any environment: a learner
/// whose step is a linear solve, not a gradient step, and which says when it is done.
struct GaussNewtonSysId;

impl Method for GaussNewtonSysId {
    fn name(&self) -> &'static str {
        "example.gauss_newton_sysid"
    }
    fn summary(&self) -> &'static str {
        "example plugin: learn dynamics parameters by Gauss–Newton steps on the one-step residuals of the data"
    }
    fn help(&self) -> &'static str {
        "Residuals r_t = f(x_t, u_t; θ) − x_{t+1} over every recorded transition; each step solves \
         (JᵀJ) δ = −Jᵀr with J = ∂f/∂θ from the engine's exact Jacobians, and the loop ends when \
         ‖δ‖ ≤ tolerance·(1 + ‖θ‖). Logs loss = Σ‖r_t‖² / trajectories and step_norm = ‖δ‖."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        vec![
            SettingSpec::int("iterations", 50, "most Gauss–Newton steps").at_least(0.0),
            SettingSpec::float("tolerance", 1e-10, "stop when ‖δ‖ ≤ tolerance·(1 + ‖θ‖)")
                .at_least(0.0),
            SettingSpec::float(
                "init_offset",
                0.5,
                "θ_0 = θ* + init_offset (every learned entry)",
            ),
        ]
    }
    fn needs_data(&self) -> bool {
        true
    }
    fn needs_learned_params(&self) -> bool {
        true
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let start: Vec<f64> = task
            .learned_truth()
            .iter()
            .map(|v| v + settings.float("init_offset"))
            .collect();
        let plan = Plan::learned(task, settings.count("iterations"));
        let tolerance = settings.float("tolerance");
        let r = task.learn.len();
        let evaluate = |theta: &[f64], it: Iteration, _: &mut RunContext| {
            let params = task.with_learned(theta);
            let (mut jtj, mut jtr, mut loss) = (DMatrix::zeros(r, r), DVector::zeros(r), 0.0);
            for demo in &task.data {
                let tr = &demo.traj;
                for t in 0..tr.horizon() {
                    let s = task.disc.stage(t);
                    let (x, u) = (tr.x[t].as_slice(), tr.u[t].as_slice());
                    let jac =
                        task.model()
                            .stage_jacobian(&task.disc, s, x, u, &params, &task.learn);
                    let res = &jac.f - &tr.x[t + 1];
                    loss += res.norm_squared();
                    jtj += jac.fp.tr_mul(&jac.fp);
                    jtr += jac.fp.tr_mul(&res);
                }
            }
            let step = jtj.cholesky().map(|c| -c.solve(&jtr)).ok_or_else(|| {
                MethodError::at(
                    it.index,
                    "JᵀJ is singular: the data do not identify the learned parameters",
                )
            })?;
            Ok(Evaluation::ranked(loss / task.data.len() as f64, step))
        };
        let mut gauss_newton = |theta: &mut [f64], step: DVector<f64>, _k: usize| {
            theta.iter_mut().zip(step.iter()).for_each(|(t, d)| *t += d);
            let size: f64 = theta.iter().map(|t| t * t).sum::<f64>().sqrt();
            Ok(Stepped {
                metrics: vec![("step_norm", step.norm())],
                done: (step.norm() <= tolerance * (1.0 + size))
                    .then(|| "Gauss–Newton step below tolerance".to_string()),
            })
        };
        learn(ctx, &plan, start, evaluate, &mut gauss_newton)?;
        Ok(())
    }
}
