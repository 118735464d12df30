//! Pontryagin Differentiable Programming (thesis ch. 3) in its three modes:
//! `pdp.ioc` (learn cost and dynamics parameters from demonstrations), `pdp.sysid` (learn
//! dynamics parameters from input/state data) and `pdp.control` (learn a plan or a policy).
//! The forward pass is the engine's solver or a rollout, the backward pass its auxiliary
//! control system; these plugins only run the outer loop.

use crate::learning::{
    init_settings, initial_params, learn, settings, timed, Evaluation, Iteration, Optimizer, Plan,
};
use crate::policies::{Lagrange, Mlp, PerStep};
use crate::warm_start::{forward, solve_pool, WarmStart};
use nalgebra::DVector;
use oclab_core::trajlog::Channel;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::{
    closed_loop_sensitivity, rollout_sensitivity, solve, AuxiliarySystem, DdpOptions, DynPolicy,
    Problem, Solution,
};
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

/// Squared distance of two trajectories' states (and controls) and its gradient terms.
fn tracking(
    x: &[DVector<f64>],
    xd: &[DVector<f64>],
    u: &[DVector<f64>],
    ud: &[DVector<f64>],
) -> (f64, Vec<DVector<f64>>, Vec<DVector<f64>>) {
    let dx: Vec<DVector<f64>> = x.iter().zip(xd).map(|(a, b)| a - b).collect();
    let du: Vec<DVector<f64>> = u.iter().zip(ud).map(|(a, b)| a - b).collect();
    let loss = dx.iter().chain(&du).map(|d| d.norm_squared()).sum();
    (
        loss,
        dx.into_iter().map(|d| d * 2.0).collect(),
        du.into_iter().map(|d| d * 2.0).collect(),
    )
}

/// Combines per-trajectory gradients under the `gradient` setting.
fn combine(gradients: Vec<DVector<f64>>, convention: &str) -> Vec<f64> {
    let n = gradients.len().max(1) as f64;
    let sum = gradients
        .into_iter()
        .reduce(|a, b| a + b)
        .unwrap_or_else(|| DVector::zeros(0));
    let scale = if convention == "sum" { 1.0 } else { 0.5 / n };
    (sum * scale).iter().copied().collect()
}

/// One demonstration's part of an imitation iteration.
struct Demo {
    sol: Solution,
    loss: f64,
    gradient: DVector<f64>,
    forward_ms: f64,
    backward_ms: f64,
    restarted: bool,
    prediction_error: Option<f64>,
}

/// How the imitation loop differentiates each optimal trajectory.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Backward {
    /// The auxiliary control system: one Riccati sweep, linear in T (PDP).
    Riccati,
    /// The same differentiated PMP conditions as one dense KKT solve, cubic in T.
    DenseKkt,
}

/// `pdp.ioc`, and its runtime baseline `baseline.diff_mpc` (same loop, dense KKT backward).
pub struct PdpIoc {
    backward: Backward,
}

impl PdpIoc {
    /// PDP's imitation mode.
    pub const PDP: Self = Self {
        backward: Backward::Riccati,
    };
    /// The differentiable-MPC stand-in (thesis Fig. 3.5, spec §8.10).
    pub const DIFF_MPC: Self = Self {
        backward: Backward::DenseKkt,
    };
}

impl Method for PdpIoc {
    fn name(&self) -> &'static str {
        match self.backward {
            Backward::Riccati => "pdp.ioc",
            Backward::DenseKkt => "baseline.diff_mpc",
        }
    }
    fn summary(&self) -> &'static str {
        match self.backward {
            Backward::Riccati => "PDP imitation (IOC/IRL mode): learn cost and dynamics parameters so the optimal trajectories match the demonstrations",
            Backward::DenseKkt => "runtime baseline (stand-in for differentiable MPC): pdp.ioc's loop with each solution differentiated by one dense KKT solve",
        }
    }
    fn help(&self) -> &'static str {
        match self.backward {
            Backward::Riccati => "Loss: mean over demonstrations of ‖ξ_θ − ξ_d‖² (states and controls). Forward pass: the engine's DDP \
         from each demonstration's x_0 over its horizon, converged to the PMP residual tolerance; it starts from the \
         previous iteration's solution moved to first order along the parameter step (u + ∂u/∂θ·Δθ), and should that \
         fail from there, from the previous solution itself, then from the environment's cold-start guess \
         (forward_restarts counts the demonstrations that needed a restart at an iteration: on a non-convex \
         objective a restarted solve may land on another local optimum, and the loss jump; \
         forward_prediction_error, from iteration 1, is the largest |u − û| between the optimum found and that \
         first-order prediction: O(Δθ²) along one branch of optima, O(1) when a solve jumps to another, with or \
         without a restart). Backward pass: the \
         auxiliary control system (one Riccati sweep for all learned parameters) and the chain rule. Logs loss, \
         grad_norm, theta/<name>, theta_error (relative distance of the learned parameters to θ*; see the spec on \
         identifiability), forward_restarts, forward_prediction_error, \
         time/forward_ms, time/backward_ms; iterates of demonstration 0 and the final trajectories go to MCAP. \
         A forward solve that fails ends the run as failed at that iteration, with its history kept.",
            Backward::DenseKkt => "A stand-in, not Amos et al.'s mpc.pytorch (the thesis's Fig. 3.5 baseline; no code of it is \
         available here): exactly pdp.ioc's loop, settings and logs, but each optimal trajectory is differentiated \
         the way a KKT-based method does — the differentiated PMP (KKT) conditions of the whole horizon assembled \
         as one dense linear system of size T(2n+m) and LU-factored (faer), O(T³), instead of PDP's Riccati \
         sweep, O(T). The gradients are the same (to rounding), so the loss curves coincide and \
         time/backward_ms is the comparison; experiments/pdp/pendulum_runtime.toml sweeps the horizon.",
        }
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = settings(10000, 1e-4);
        s.extend(init_settings(0.45));
        s.push(
            SettingSpec::float(
                "tolerance",
                1e-9,
                "PMP residual tolerance of the forward solves",
            )
            .at_least(0.0),
        );
        s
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
        let opts = DdpOptions {
            tolerance: settings.float("tolerance"),
            ..DdpOptions::default()
        };
        let convention = settings.text("gradient").to_string();
        let iterations = settings.count("iterations");
        let start = initial_params(&task.params, &task.learn, settings, ctx)?;
        let start: Vec<f64> = task.learn.iter().map(|&i| start[i]).collect();
        // The first solves start from the environment's cold-start guess; later ones are warm.
        let cold: Vec<Option<Vec<DVector<f64>>>> = task
            .data
            .iter()
            .map(|d| task.env.cold_start(&task.params, d.traj.horizon()))
            .collect();
        let mut warm: Vec<Option<WarmStart>> = cold.iter().map(|_| None).collect();
        let mut last: Vec<Solution> = Vec::new();
        let plan = Plan::learned(task, iterations);
        let mut optimizer = Optimizer::new(settings, start.len());
        let pool = solve_pool(ctx.threads(), task.data.len())?;
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let k = it.index;
            let params = task.with_learned(theta);
            // The demonstrations are independent: with spare cores they are solved and
            // differentiated in parallel, and combined in their order either way.
            let demo = |i: usize, warm: &mut Option<WarmStart>| -> Result<Demo, MethodError> {
                let data = &task.data[i];
                let problem =
                    task.problem_over(data.traj.x[0].as_slice(), &params, data.traj.horizon())?;
                let (solved, forward_ms) = timed(|| {
                    forward(
                        &problem,
                        theta,
                        &task.learn,
                        warm.as_mut(),
                        cold[i].as_deref(),
                        &opts,
                    )
                });
                let solved = solved.map_err(|e| {
                    MethodError::at(
                        k,
                        format!("forward solve of demonstration {i} at θ = {theta:?}: {e}"),
                    )
                })?;
                let (restarted, prediction_error) = (solved.restarted, solved.prediction_error);
                let solved = solved.solved;
                let (sens, ms) = timed(|| match self.backward {
                    Backward::Riccati => solved.sensitivity(&task.learn),
                    Backward::DenseKkt => {
                        AuxiliarySystem::of(&solved, &task.learn).and_then(|aux| aux.solve_dense())
                    }
                });
                let (sol, curvature) = solved.into_parts();
                let sens = sens.map_err(|e| {
                    MethodError::at(k, format!("auxiliary system of demonstration {i}: {e}"))
                })?;
                let (loss, gx, gu) = tracking(&sol.traj.x, &data.traj.x, &sol.traj.u, &data.traj.u);
                let (gradient, ms2) = timed(|| sens.chain(&gx, &gu));
                *warm = Some(WarmStart {
                    theta: theta.to_vec(),
                    u: sol.traj.u.clone(),
                    sens,
                    curvature: Some(curvature),
                });
                Ok(Demo {
                    sol,
                    loss,
                    gradient,
                    forward_ms,
                    backward_ms: ms + ms2,
                    restarted,
                    prediction_error,
                })
            };
            let each = |(i, w): (usize, &mut Option<WarmStart>)| demo(i, w);
            let demos: Vec<Result<Demo, MethodError>> = match &pool {
                Some(pool) => pool.install(|| warm.par_iter_mut().enumerate().map(each).collect()),
                None => warm.iter_mut().enumerate().map(each).collect(),
            };
            let (mut forward_ms, mut backward_ms, mut loss) = (0.0, 0.0, 0.0);
            let mut restarts = 0;
            let mut prediction_error: Option<f64> = None;
            let mut grads = Vec::with_capacity(task.data.len());
            last.clear();
            for (i, d) in demos.into_iter().enumerate() {
                let d = d?;
                forward_ms += d.forward_ms;
                backward_ms += d.backward_ms;
                loss += d.loss;
                restarts += usize::from(d.restarted);
                if let Some(e) = d.prediction_error {
                    prediction_error = Some(prediction_error.map_or(e, |p: f64| p.max(e)));
                }
                grads.push(d.gradient);
                if i == 0 && it.logs_iterate(ctx) {
                    let sol = &d.sol;
                    ctx.trajectory(
                        Channel::Iterate,
                        it.step(),
                        &sol.traj,
                        Some(&sol.costate),
                        Some(sol.cost),
                        Some(d.loss),
                    )?;
                }
                last.push(d.sol);
            }
            let n = task.data.len() as f64;
            let e = Evaluation::ranked(loss / n, combine(grads, &convention))
                .metric("forward_restarts", restarts as f64)
                .metric("time/forward_ms", forward_ms)
                .metric("time/backward_ms", backward_ms);
            Ok(match prediction_error {
                Some(p) => e.metric("forward_prediction_error", p),
                None => e,
            })
        };
        learn(ctx, &plan, start, evaluate, &mut optimizer)?;
        for (i, sol) in last.iter().enumerate() {
            ctx.trajectory(
                Channel::Final,
                i as u64,
                &sol.traj,
                Some(&sol.costate),
                Some(sol.cost),
                None,
            )?;
        }
        Ok(())
    }
}

/// `pdp.sysid`.
pub struct PdpSysId;

impl Method for PdpSysId {
    fn name(&self) -> &'static str {
        "pdp.sysid"
    }
    fn summary(&self) -> &'static str {
        "PDP system identification: learn dynamics parameters so rollouts under the recorded inputs match the recorded states"
    }
    fn help(&self) -> &'static str {
        "Loss: mean over recorded trajectories of Σ_t ‖x_t(θ) − x^o_t‖², rolling out the recorded inputs from the \
         recorded x_0. The sensitivity X_{t+1} = F_t X_t + E_t is carried along the rollout, so time/forward_ms \
         holds both passes and time/backward_ms the chain rule. Use `[env.data] source = \"random_inputs\"`."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = settings(10000, 1e-4);
        s.extend(init_settings(0.3));
        s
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
        let convention = settings.text("gradient").to_string();
        let iterations = settings.count("iterations");
        let start = initial_params(&task.params, &task.learn, settings, ctx)?;
        let start: Vec<f64> = task.learn.iter().map(|&i| start[i]).collect();
        let plan = Plan::learned(task, iterations);
        let mut optimizer = Optimizer::new(settings, start.len());
        let mut last = Vec::new();
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let k = it.index;
            let params = task.with_learned(theta);
            let (mut forward_ms, mut backward_ms, mut loss) = (0.0, 0.0, 0.0);
            let mut grads = Vec::with_capacity(task.data.len());
            last.clear();
            for (i, demo) in task.data.iter().enumerate() {
                let problem =
                    task.problem_over(demo.traj.x[0].as_slice(), &params, demo.traj.horizon())?;
                let (out, ms) = timed(|| rollout_sensitivity(&problem, &demo.traj.u, &task.learn));
                forward_ms += ms;
                let (traj, sens) =
                    out.map_err(|e| MethodError::at(k, format!("rollout of trajectory {i}: {e}")))?;
                let no_u: Vec<DVector<f64>> = Vec::new();
                let (l, gx, _) = tracking(&traj.x, &demo.traj.x, &no_u, &no_u);
                let (g, ms) = timed(|| sens.chain(&gx, &[]));
                backward_ms += ms;
                loss += l;
                grads.push(g);
                if i == 0 && it.logs_iterate(ctx) {
                    ctx.trajectory(Channel::Iterate, it.step(), &traj, None, None, Some(l))?;
                }
                last.push(traj);
            }
            Ok(
                Evaluation::ranked(loss / task.data.len() as f64, combine(grads, &convention))
                    .metric("time/forward_ms", forward_ms)
                    .metric("time/backward_ms", backward_ms),
            )
        };
        learn(ctx, &plan, start, evaluate, &mut optimizer)?;
        for (i, traj) in last.iter().enumerate() {
            ctx.trajectory(Channel::Final, i as u64, traj, None, None, None)?;
        }
        Ok(())
    }
}

/// The engine's DDP optimum of `problem` (x_0 number `i`), from the environment's cold start.
fn reference_optimum(task: &Task, problem: &Problem, i: usize) -> Result<Solution, MethodError> {
    let guess = task.env.cold_start(&task.params, task.horizon);
    solve(problem, guess.as_deref(), &DdpOptions::default()).map_err(|e| MethodError::Failed {
        iteration: None,
        reason: format!("reference optimum from x0 {i}: {e}"),
    })
}

/// `pdp.control`.
pub struct PdpControl;

impl Method for PdpControl {
    fn name(&self) -> &'static str {
        "pdp.control"
    }
    fn summary(&self) -> &'static str {
        "PDP control/planning mode: learn an open-loop plan (Lagrange polynomial, per-step) or a tanh feedback policy by minimizing the control cost"
    }
    fn help(&self) -> &'static str {
        "Loss: the environment's cost Σ c + h of the closed-loop rollout from each x_0 (mean over x_0), \
         differentiated exactly through the loop (X_{t+1} = F X + G (π_x X + π_θ)). Policies: `lagrange` \
         (degree N, pivots t_i = i·T/N, θ = controls at the pivots), `per_step` (one control per step, the \
         reference code's \"N = T\"), `mlp` (tanh hidden layers of width `hidden_width` (0: n), linear \
         output; the reference uses two hidden layers of width n). θ_0 ~ N(0, init_std²) per entry, \
         seeded by the run; with `init = \"optimum\"` (a plan from a single x_0 only) θ_0 is instead the \
         plan through the engine's DDP optimum plus that noise — the reference's rocket-landing set-up \
         (θ_0 = optimum + 5·N(0, 1)); a Lagrange plan takes the optimum's controls at its pivots, \
         rounded to a step (t = T at step T − 1). At the end the engine's DDP optimum from the same \
         x_0 is logged as oc_optimum with optimality_gap = (loss − optimum)/|optimum|."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = settings(1000, 1e-4);
        s.extend([
            SettingSpec::choice(
                "policy",
                &["lagrange", "per_step", "mlp"],
                "the parameterization of the controls",
            ),
            SettingSpec::int("degree", 5, "Lagrange polynomial degree N").at_least(0.0),
            SettingSpec::int("hidden_layers", 2, "hidden layers of the mlp").at_least(0.0),
            SettingSpec::int(
                "hidden_width",
                0,
                "width of each hidden layer (0: the state dimension n)",
            ).at_least(0.0),
            SettingSpec::float("init_std", 1.0, "θ_0 ~ N(0, init_std²)").at_least(0.0),
            SettingSpec::choice(
                "init",
                &["random", "optimum"],
                "random: θ_0 is the noise alone (the thesis); optimum: the plan through the DDP optimum plus the noise",
            ),
        ]);
        s
    }
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let info = task.model().info();
        let (n, m, horizon) = (info.n(), info.m(), task.horizon);
        let policy: Box<dyn DynPolicy> = match settings.text("policy") {
            "lagrange" => Box::new(Lagrange::new(n, m, settings.count("degree"), horizon)),
            "per_step" => Box::new(PerStep::new(n, m, horizon)),
            _ => {
                let width = match settings.count("hidden_width") {
                    0 => n,
                    w => w,
                };
                let mut sizes = vec![n];
                sizes.extend(std::iter::repeat_n(width, settings.count("hidden_layers")));
                sizes.push(m);
                Box::new(Mlp::new(sizes))
            }
        };
        let normal = Normal::new(0.0, settings.float("init_std").abs()).map_err(|e| {
            MethodError::Failed {
                iteration: None,
                reason: e.to_string(),
            }
        })?;
        let problems = task
            .x0
            .iter()
            .map(|x0| task.problem(x0, &task.params))
            .collect::<Result<Vec<_>, _>>()?;
        let mut optima = Vec::new();
        let mut start = vec![0.0; policy.param_count()];
        if settings.text("init") == "optimum" {
            let failed = |reason: String| MethodError::Failed {
                iteration: None,
                reason,
            };
            if problems.len() != 1 {
                return Err(failed(format!(
                    "init = \"optimum\" starts a plan from one x_0's optimum, but the environment has {} initial states; give one `x0`",
                    problems.len()
                )));
            }
            let optimum = reference_optimum(task, &problems[0], 0)?;
            start = match settings.text("policy") {
                "per_step" => PerStep::params_through(&optimum.traj.u),
                "lagrange" => Lagrange::new(n, m, settings.count("degree"), horizon)
                    .params_through(&optimum.traj.u),
                other => {
                    return Err(failed(format!(
                        "init = \"optimum\" needs an open-loop plan (policy = \"per_step\" or \"lagrange\"), not policy = \"{other}\""
                    )))
                }
            };
            optima.push(optimum);
        }
        let mut rng = ctx.rng(2);
        for v in &mut start {
            *v += normal.sample(&mut rng);
        }
        let plan = Plan::numbered(settings.count("iterations"), start.len());
        let mut optimizer = Optimizer::new(settings, start.len());
        let mut finals = Vec::new();
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let k = it.index;
            let (mut loss, mut grad) = (0.0, DVector::zeros(theta.len()));
            finals.clear();
            let started = std::time::Instant::now();
            for (i, problem) in problems.iter().enumerate() {
                let roll =
                    closed_loop_sensitivity(problem, policy.as_ref(), theta).map_err(|e| {
                        MethodError::at(k, format!("closed-loop rollout from x0 {i}: {e}"))
                    })?;
                loss += roll.cost;
                grad += &roll.gradient;
                if i == 0 && it.logs_iterate(ctx) {
                    ctx.trajectory(
                        Channel::Iterate,
                        it.step(),
                        &roll.traj,
                        None,
                        Some(roll.cost),
                        Some(roll.cost),
                    )?;
                }
                finals.push((roll.traj, roll.cost));
            }
            let count = problems.len() as f64;
            // The rollout and its sensitivity are one pass here.
            let both = started.elapsed().as_secs_f64() * 1e3;
            Ok(
                Evaluation::ranked(loss / count, (grad / count).iter().copied().collect())
                    .metric("time/forward_ms", both)
                    .metric("time/backward_ms", 0.0),
            )
        };
        learn(ctx, &plan, start, evaluate, &mut optimizer)?;
        let (mut optimum, mut achieved) = (0.0, 0.0);
        for (i, (traj, cost)) in finals.iter().enumerate() {
            ctx.trajectory(
                Channel::Final,
                i as u64,
                traj,
                None,
                Some(*cost),
                Some(*cost),
            )?;
            if optima.len() <= i {
                optima.push(reference_optimum(task, &problems[i], i)?);
            }
            let sol = &optima[i];
            optimum += sol.cost;
            achieved += cost;
        }
        let count = finals.len() as f64;
        ctx.metrics(
            0,
            &[
                ("oc_optimum", optimum / count),
                ("optimality_gap", (achieved - optimum) / optimum.abs()),
            ],
        )
    }
}
