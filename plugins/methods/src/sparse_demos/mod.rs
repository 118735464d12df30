//! Learning from sparse demonstrations (thesis ch. 4): a cost function and a time warp learned
//! from a few waypoints of an observation, so that the optimal motion passes close to them.
//!
//! The environment carries the warp (its option `time_warp`: the model on the demonstration's
//! time axis τ, θ gaining `beta1 …`); this method only sees a differentiable system and its
//! observation maps. Each iteration solves the (warped) optimal-control problem, fits the
//! waypoints, differentiates the fit through the auxiliary control system (the differential
//! PMP of Lemma 4.4.1, exact for the discretized problem), steps, and projects the warp onto
//! increasing ones.

mod gauss_newton;
pub mod keyframes;
mod reproduction;
pub mod waypoints;

use crate::learning::{
    init_settings, initial_params, learn, settings, timed, Evaluation, Iteration, Optimizer, Plan,
};
use crate::warm_start::{forward, solve_pool, WarmStart};
use gauss_newton::LevenbergMarquardt;
use nalgebra::DVector;
use oclab_core::learning::{Step, Stepped};
use oclab_core::trajlog::Channel;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::{solve, DdpOptions, DynObservation, Solution, TimeWarp};
use reproduction::{observed_over, Reproduction};
use std::sync::Arc;
use waypoints::{Fit, Waypoints};

/// The smallest warp coefficient a projected step leaves (the thesis's code: β_i ≥ 1e-8, which
/// keeps `dw/dτ > 0` on τ ≥ 0).
const WARP_FLOOR: f64 = 1e-8;

/// Most DDP iterations of a Gauss–Newton trial's solve (warm-started at the optimum the step
/// leaves; accepted steps need a few to a few tens).
const TRIAL_ITERATIONS: usize = 100;

/// How the gradient of the waypoint loss is obtained.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Gradient {
    /// The auxiliary control system of the solved problem (the thesis's method).
    Pmp,
    /// Central finite differences of the loss, two solves per learned value (Fig. 4.7's baseline).
    Numerical,
}

/// `sparse_demos`, and its numerical-gradient baseline `sparse_demos.numerical_gradient`.
pub struct SparseDemos {
    gradient: Gradient,
}

impl SparseDemos {
    /// The thesis's method.
    pub const PMP: Self = Self {
        gradient: Gradient::Pmp,
    };
    /// The same loop with finite-difference gradients.
    pub const NUMERICAL: Self = Self {
        gradient: Gradient::Numerical,
    };
}

impl Method for SparseDemos {
    fn name(&self) -> &'static str {
        match self.gradient {
            Gradient::Pmp => "sparse_demos",
            Gradient::Numerical => "sparse_demos.numerical_gradient",
        }
    }
    fn summary(&self) -> &'static str {
        match self.gradient {
            Gradient::Pmp => "learning from sparse demonstrations (thesis ch. 4): cost weights and a time warp from a few waypoints of an observation",
            Gradient::Numerical => "baseline (thesis Fig. 4.7): sparse_demos's loop with the gradient by central finite differences of the loss",
        }
    }
    fn help(&self) -> &'static str {
        "Loss (thesis eq. 4.38): L = Σ_i w_i ‖g(x(τ_i)) − y*_i‖² over the waypoints (τ_i, y*_i) of the \
         observation map `observation` of the environment, x(τ) interpolated linearly between the steps' nodes. \
         The waypoints are listed (`waypoint_times`, and `waypoint_values` with one row per waypoint) or drawn \
         from the optimal trajectory under the environment's own parameters (`waypoints = \"truth\"`; θ* is \
         then known and theta_error logged). Learn cost weights with `learn = [...]`; a time warp comes from \
         the environment's option `time_warp = s` (its coefficients beta1 … betas are then parameters to learn, \
         and the horizon is the demonstration's, T = horizon × dt). Each iteration: DDP solves the problem \
         (warm-started as pdp.ioc's), the auxiliary control system gives ∂x_t/∂θ (sparse_demos) or central \
         differences of the loss with relative step fd_step do (sparse_demos.numerical_gradient), and the \
         optimizer steps: gd / adam / nesterov on the gradient (`gradient = \"half_mean\"`, the default, steps \
         with ½ dL/dθ as the thesis's code, whose learning rates assume it), or gauss_newton \
         (Levenberg–Marquardt on the residuals; a rejected trial shows as a rise of the loss). Learned warp \
         coefficients are projected onto β_i ≥ 1e-8 (increasing warps); the initial warp must be increasing \
         on [0, T]. Logs loss, grad_norm, waypoint_error (largest ‖g − y*‖), theta/<name>, theta_error when θ* \
         is known, robot_horizon (w_β(T)), waypoint_time/<i> (w_β(τ_i), robot time), waypoints and \
         waypoints_needed (⌈learned / dim y⌉, eq. 4.52: fewer waypoints cannot identify θ), lm_damping, \
         time/forward_ms, time/backward_ms; the iterates and the final trajectory go to MCAP. With \
         `reproduce_horizon`, the learned cost and warp are solved once more over that many steps (a new \
         duration, thesis Fig. 4.6) and compared with θ*'s optimal motion over them: reproduction_error, \
         reproduction_max_error and the series reproduced/<y>, truth/<y> (step = node)."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let mut s = settings(100, 1e-2);
        for spec in s.iter_mut().filter(|s| s.name == "optimizer") {
            *spec = SettingSpec::choice(
                "optimizer",
                &["gd", "adam", "nesterov", "gauss_newton"],
                "gd: plain gradient descent (the thesis); adam; nesterov (momentum 0.9); gauss_newton: Levenberg–Marquardt on the waypoint residuals (lr and max_step do not apply)",
            );
        }
        s.extend(init_settings(0.5));
        s.extend(demonstration_settings());
        s.extend([
            SettingSpec::flag(
                "known_truth",
                false,
                "with listed waypoints: they come from the environment's parameters, so log theta_error against them",
            ),
            SettingSpec::float("tolerance", 1e-10, "PMP residual tolerance of the forward solves").at_least(0.0),
            SettingSpec::float(
                "lm_damping",
                1e-2,
                "gauss_newton: the initial damping μ of (JᵀJ + μ diag JᵀJ) Δ = −Jᵀr (larger: shorter first steps, nearer gradient descent; Nielsen's rule adapts it from there)",
            )
            .at_least(0.0),
            SettingSpec::float(
                "fd_step",
                1e-5,
                "sparse_demos.numerical_gradient: central-difference step, relative to max(1, |θ_j|)",
            )
            .at_least(0.0),
        ]);
        s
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
        let setup = |reason: String| MethodError::Failed {
            iteration: None,
            reason,
        };
        let observation = observation(task, settings.text("observation")).map_err(setup)?;
        let opts = solver_options(settings);
        let x0 = task.x0[0].as_slice();
        let (dt, horizon) = (task.disc.dt, task.horizon);
        let cold = task.env.cold_start(&task.params, horizon);
        let from_truth = settings.text("waypoints") == "truth";
        let waypoints =
            demonstration(task, settings, observation.as_ref(), &opts).map_err(setup)?;
        let reproduce = match settings.count("reproduce_horizon") {
            0 => None,
            h => Some(Reproduction::new(task, observation.as_ref(), h, &opts).map_err(setup)?),
        };

        let start = initial_params(&task.params, &task.learn, settings, ctx)?;
        let warp = task
            .env
            .time_warp
            .map(|w| (w, task.params.len() - w.degree));
        if let Some((w, first)) = warp {
            increasing(w, &start[first..], dt * horizon as f64).map_err(setup)?;
        }
        let warp_entries: Vec<usize> = match warp {
            Some((_, first)) => (0..task.learn.len())
                .filter(|&c| task.learn[c] >= first)
                .collect(),
            None => Vec::new(),
        };
        let start: Vec<f64> = task.learn.iter().map(|&i| start[i]).collect();
        let mut plan = Plan::learned(task, settings.count("iterations"));
        if !(from_truth || settings.flag("known_truth")) {
            plan.truth = None;
        }
        let dim = observation.names().len();
        ctx.metric("waypoints", 0, waypoints.len() as f64)?;
        ctx.metric("waypoints_needed", 0, task.learn.len().div_ceil(dim) as f64)?;

        let half = settings.text("gradient") == "half_mean";
        let fd_step = settings.float("fd_step");
        let mut warm: Option<WarmStart> = None;
        let mut last: Option<Solution> = None;
        let pool = solve_pool(ctx.threads(), 1)?;
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let k = it.index;
            let params = task.with_learned(theta);
            let problem = task.problem(x0, &params)?;
            let (solved, forward_ms) = timed(|| {
                let mut solve = || {
                    let cold = cold.as_deref();
                    forward(&problem, theta, &task.learn, warm.as_mut(), cold, &opts)
                };
                match &pool {
                    Some(pool) => pool.install(solve),
                    None => solve(),
                }
            });
            let solved = solved
                .map_err(|e| MethodError::at(k, format!("forward solve at θ = {theta:?}: {e}")))?;
            let restarted = solved.restarted;
            let solved = solved.solved;
            let (sens, sens_ms) = timed(|| solved.sensitivity(&task.learn));
            let sens = sens.map_err(|e| MethodError::at(k, format!("auxiliary system: {e}")))?;
            let (sol, curvature) = solved.into_parts();
            let (fit, fit_ms) = timed(|| {
                waypoints.fit(
                    observation.as_ref(),
                    &sol.traj.x,
                    &params,
                    Some((&sens, &task.learn)),
                )
            });
            let (gradient, numerical_ms) = match self.gradient {
                Gradient::Pmp => (fit.gradient().expect("with a sensitivity"), 0.0),
                Gradient::Numerical => {
                    let (g, ms) = timed(|| {
                        numerical_gradient(
                            task,
                            theta,
                            &sol,
                            &waypoints,
                            observation.as_ref(),
                            fd_step,
                            &opts,
                        )
                    });
                    (g.map_err(|e| MethodError::at(k, e))?, ms)
                }
            };
            let gradient: Vec<f64> = gradient
                .iter()
                .map(|g| if half { 0.5 * g } else { *g })
                .collect();
            if let Some((w, first)) = warp {
                let beta = &params[first..];
                ctx.metric(
                    "robot_horizon",
                    it.step(),
                    w.time(dt * horizon as f64, beta),
                )?;
                for (i, tau) in waypoints.times.iter().enumerate() {
                    ctx.metric(&format!("waypoint_time/{i}"), it.step(), w.time(*tau, beta))?;
                }
            }
            if it.logs_iterate(ctx) {
                ctx.trajectory(
                    Channel::Iterate,
                    it.step(),
                    &sol.traj,
                    Some(&sol.costate),
                    Some(sol.cost),
                    Some(fit.loss),
                )?;
            }
            let e = Evaluation::ranked(
                fit.loss,
                Signal {
                    gradient,
                    fit: fit.clone(),
                    controls: sol.traj.u.clone(),
                },
            )
            .metric("waypoint_error", fit.worst)
            .metric("forward_restarts", f64::from(u8::from(restarted)))
            .metric("time/forward_ms", forward_ms)
            .metric("time/backward_ms", sens_ms + fit_ms + numerical_ms);
            warm = Some(WarmStart {
                theta: theta.to_vec(),
                u: sol.traj.u.clone(),
                sens,
                curvature: Some(curvature),
            });
            last = Some(sol);
            Ok(e)
        };
        let rule = match settings.text("optimizer") {
            "gauss_newton" => {
                Rule::GaussNewton(LevenbergMarquardt::new(settings.float("lm_damping"), 1e-12))
            }
            _ => Rule::Gradient(Optimizer::new(settings, start.len())),
        };
        // A Gauss–Newton trial: its solve starts from the optimum it steps from, and one that
        // needs more than TRIAL_ITERATIONS iterations from there is a step too far (rejected,
        // as an unsolvable one: the damping grows) rather than a minute of DDP iterations.
        let trial_opts = DdpOptions {
            max_iterations: TRIAL_ITERATIONS,
            ..opts.clone()
        };
        let trial = |theta: &[f64], controls: &[DVector<f64>]| {
            loss_at(
                task,
                &waypoints,
                observation.as_ref(),
                &trial_opts,
                theta,
                controls,
            )
            .ok()
        };
        let mut step = OuterStep {
            rule,
            warp_entries,
            trial,
        };
        let outcome = learn(ctx, &plan, start, evaluate, &mut step)?;
        if let Some(truth) = &reproduce {
            let params = task.with_learned(&outcome.theta);
            let reproduced =
                observed_over(task, observation.as_ref(), &params, truth.horizon, &opts).map_err(
                    |e| {
                        setup(format!(
                            "the learned motion over {} steps: {e}",
                            truth.horizon
                        ))
                    },
                )?;
            truth.log(ctx, &reproduced)?;
        }
        if let Some(sol) = &last {
            ctx.trajectory(
                Channel::Final,
                0,
                &sol.traj,
                Some(&sol.costate),
                Some(sol.cost),
                None,
            )?;
        }
        Ok(())
    }
}

/// The settings that give the waypoints (shared with `sparse_demos.keyframes`).
fn demonstration_settings() -> Vec<SettingSpec> {
    vec![
        SettingSpec::text(
            "observation",
            "",
            "the environment's observation map the waypoints record (e.g. angle, joints, end_effector, position, pose)",
        ),
        SettingSpec::choice(
            "waypoints",
            &["listed", "truth"],
            "listed: waypoint_values; truth: the observation along the optimal trajectory under the environment's parameters (θ*), at waypoint_times",
        ),
        SettingSpec::list("waypoint_times", "times τ_i of the waypoints on the demonstration's axis [s], within [0, horizon × dt]"),
        SettingSpec::list("waypoint_values", "y*_i, one row of dim(y) numbers per waypoint (waypoints = \"listed\")"),
        SettingSpec::list("waypoint_weights", "w_i of the loss, one per waypoint (empty: all 1)"),
        SettingSpec::int(
            "reproduce_horizon",
            0,
            "after learning, reproduce the motion over this many steps of dt (thesis Fig. 4.6: twice the demonstration's) and log reproduction_error against θ*'s optimal motion over them; 0: none",
        )
        .at_least(0.0),
    ]
}

/// DDP with the `tolerance` setting (both methods have it).
fn solver_options(settings: &Settings) -> DdpOptions {
    DdpOptions {
        tolerance: settings.float("tolerance"),
        ..DdpOptions::default()
    }
}

/// The waypoints the settings give: listed, or drawn from θ*'s optimal trajectory.
fn demonstration(
    task: &Task,
    settings: &Settings,
    observation: &dyn DynObservation,
    opts: &DdpOptions,
) -> Result<Waypoints, String> {
    let (dt, horizon) = (task.disc.dt, task.horizon);
    let times = settings.floats("waypoint_times");
    if settings.text("waypoints") == "truth" {
        let problem = task
            .problem(task.x0[0].as_slice(), &task.params)
            .map_err(|e| e.to_string())?;
        let cold = task.env.cold_start(&task.params, horizon);
        let truth = solve(&problem, cold.as_deref(), opts)
            .map_err(|e| format!("the optimal trajectory under θ* (waypoints = \"truth\"): {e}"))?;
        Waypoints::sampled(times, observation, &truth.traj, &task.params, dt)
    } else {
        Waypoints::new(
            times,
            settings.floats("waypoint_values"),
            observation.names().len(),
            settings.floats("waypoint_weights"),
            dt,
            horizon,
        )
    }
}

/// The observation map `name` of the task's environment.
fn observation(task: &Task, name: &str) -> Result<Arc<dyn DynObservation>, String> {
    let known: Vec<&str> = task.env.observations.keys().map(String::as_str).collect();
    if name.is_empty() {
        return Err(format!(
            "setting `observation` is not set: name what the waypoints record, one of {}",
            known.join(", ")
        ));
    }
    task.env.observations.get(name).cloned().ok_or_else(|| {
        format!(
            "setting `observation`: the environment `{}` has no observation map `{name}` (it has {})",
            task.env_label,
            known.join(", ")
        )
    })
}

/// Checks that the warp with coefficients `beta` increases on `[0, horizon]`.
fn increasing(warp: TimeWarp, beta: &[f64], horizon: f64) -> Result<(), String> {
    let (rate, at) = warp.slowest(beta, horizon);
    if rate > 0.0 {
        return Ok(());
    }
    let names = warp.names();
    let listed: Vec<String> = names
        .iter()
        .zip(beta)
        .map(|(n, b)| format!("{n} = {b}"))
        .collect();
    Err(format!(
        "the initial time warp ({}) is not increasing on [0, {horizon}] s: dw/dτ = {rate:.4} at τ = {at:.4} s; start from coefficients with dw/dτ > 0 there, e.g. beta1 > 0 and the others ≥ 0",
        listed.join(", ")
    ))
}

/// The waypoint loss at learned values `theta`, solved from `controls` (no sensitivity).
fn loss_at(
    task: &Task,
    waypoints: &Waypoints,
    observation: &dyn DynObservation,
    opts: &DdpOptions,
    theta: &[f64],
    controls: &[DVector<f64>],
) -> Result<f64, String> {
    let params = task.with_learned(theta);
    let problem = task
        .problem(task.x0[0].as_slice(), &params)
        .map_err(|e| e.to_string())?;
    let sol = solve(&problem, Some(controls), opts).map_err(|e| e.to_string())?;
    Ok(waypoints.fit(observation, &sol.traj.x, &params, None).loss)
}

/// `dL/dθ` by central differences, each point solved from the current optimum's controls.
fn numerical_gradient(
    task: &Task,
    theta: &[f64],
    at: &Solution,
    waypoints: &Waypoints,
    observation: &dyn DynObservation,
    step: f64,
    opts: &DdpOptions,
) -> Result<DVector<f64>, String> {
    let loss = |theta: &[f64]| {
        loss_at(task, waypoints, observation, opts, theta, &at.traj.u)
            .map_err(|e| format!("finite-difference solve at θ = {theta:?}: {e}"))
    };
    let mut g = DVector::zeros(theta.len());
    for j in 0..theta.len() {
        let h = step * theta[j].abs().max(1.0);
        let mut plus = theta.to_vec();
        plus[j] += h;
        let mut minus = theta.to_vec();
        minus[j] -= h;
        g[j] = (loss(&plus)? - loss(&minus)?) / (2.0 * h);
    }
    Ok(g)
}

/// What one evaluation hands the step.
struct Signal {
    /// The gradient the optimizers step with (under the `gradient` convention).
    gradient: Vec<f64>,
    /// The fit, with its residuals and Jacobian (Gauss–Newton).
    fit: Fit,
    /// The optimal controls at θ (where Gauss–Newton trials start their solves).
    controls: Vec<DVector<f64>>,
}

/// The outer update.
enum Rule {
    Gradient(Optimizer),
    GaussNewton(LevenbergMarquardt),
}

/// The update, then the projection of the learned warp coefficients onto `β_i ≥ 1e-8`.
struct OuterStep<T> {
    rule: Rule,
    /// Positions of the learned warp coefficients in θ.
    warp_entries: Vec<usize>,
    /// The loss at a trial θ, solved from the given controls (`None`: no solution).
    trial: T,
}

impl<T: FnMut(&[f64], &[DVector<f64>]) -> Option<f64>> Step<Signal> for OuterStep<T> {
    fn inspect(&self, signal: &Signal) -> Vec<(&'static str, f64)> {
        let norm = signal.gradient.iter().map(|g| g * g).sum::<f64>().sqrt();
        vec![("grad_norm", norm)]
    }
    fn hint(&self) -> &'static str {
        match self.rule {
            Rule::Gradient(_) => "; try a smaller lr",
            Rule::GaussNewton(_) => "",
        }
    }
    fn step(
        &mut self,
        theta: &mut [f64],
        signal: Signal,
        k: usize,
    ) -> Result<Stepped, MethodError> {
        let entries = &self.warp_entries;
        let project = |theta: &mut [f64]| {
            for &c in entries {
                theta[c] = theta[c].max(WARP_FLOOR);
            }
        };
        match &mut self.rule {
            Rule::Gradient(o) => {
                let stepped = o.step(theta, signal.gradient, k)?;
                project(theta);
                Ok(stepped)
            }
            Rule::GaussNewton(lm) => {
                let controls = signal.controls;
                let trial = &mut self.trial;
                lm.step(theta, signal.fit, project, |t| trial(t, &controls))
            }
        }
    }
}
