//! The one learning loop every learner runs on. It owns the iterations and why they stopped,
//! Ctrl-C, the logging every learner shares (`loss`, `theta/<name>`, `theta_error`, the step's
//! metrics such as `grad_norm`, `time/iteration_ms`, initial and final θ), non-finite
//! detection, and failure with the history kept. A learner supplies two things: an
//! evaluation of θ (its loss, its own metrics and iterate logging, and a *signal*) and a
//! [`Step`] that turns the signal into the next θ — a gradient optimizer
//! ([`super::Optimizer`]), a closed-form solve, or a set-valued update such as a cutting plane.

use crate::store::ParamKind;
use crate::{MethodError, RunContext, Task};
use std::time::Instant;

/// Up to this many named values are logged as `theta/<name>` at every iteration; more (a
/// per-step plan, a policy network) only at the run's iterate steps (`iterate_every`, and the
/// last): 150 plan entries over 50 000 iterations would be 7.5 million rows (≈ 2 GB).
pub const THETA_LOGGED_EVERY_ITERATION: usize = 32;

/// Above this many named values (GAIL's 400–300 policy has 120 000), `theta/<name>` is not
/// logged at all: θ is kept only as the run's initial and final parameters.
pub const THETA_LOGGED_AT_ITERATES: usize = 10_000;

/// Which iteration an evaluation belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Iteration {
    /// 0 for θ_0; the loop evaluates θ_k after k updates.
    pub index: usize,
    /// Whether no update follows (the iteration cap, or the step said it was done).
    pub last: bool,
}

impl Iteration {
    /// The metric step of this iteration.
    pub fn step(self) -> u64 {
        self.index as u64
    }
    /// Whether this iteration's iterate goes to the trajectory log (`iterate_every`, the last).
    pub fn logs_iterate(self, ctx: &RunContext) -> bool {
        ctx.log_iterate(self.index, self.last)
    }
}

/// What one evaluation of θ reports.
pub struct Evaluation<S> {
    /// The loss the leaderboard ranks, logged as `loss`; `None` on iterations that do not
    /// compute it (a learner that evaluates its ranked loss only every `eval_every`).
    pub loss: Option<f64>,
    /// The learner's other metrics of this iteration (its own objective, pass timings).
    pub metrics: Vec<(&'static str, f64)>,
    /// What the step consumes: a gradient, a cut, or `()` for a step that needs nothing.
    pub signal: S,
}

impl<S> Evaluation<S> {
    /// An evaluation with a ranked `loss`.
    pub fn ranked(loss: f64, signal: S) -> Self {
        Self {
            loss: Some(loss),
            metrics: Vec::new(),
            signal,
        }
    }
    /// An evaluation without a ranked loss at this iteration.
    pub fn unranked(signal: S) -> Self {
        Self {
            loss: None,
            metrics: Vec::new(),
            signal,
        }
    }
    /// Adds metric `name` = `value` (logged at this iteration, checked finite).
    pub fn metric(mut self, name: &'static str, value: f64) -> Self {
        self.metrics.push((name, value));
        self
    }
}

/// What a step reports.
#[derive(Default)]
pub struct Stepped {
    /// Metrics of the step, logged at the iteration it started from.
    pub metrics: Vec<(&'static str, f64)>,
    /// `Some(reason)`: the step reached its answer; θ is evaluated once more and the loop ends.
    pub done: Option<String>,
}

/// How a learner moves θ from an evaluation's signal.
///
/// Closures `|θ, signal, k| -> Result<Stepped, MethodError>` are steps too.
pub trait Step<S> {
    /// Metrics of the signal, logged with its evaluation (a gradient's norm).
    fn inspect(&self, _signal: &S) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
    /// What the message of a non-finite value suggests (e.g. "; try a smaller lr").
    fn hint(&self) -> &'static str {
        ""
    }
    /// Moves `theta` (θ_k, evaluated at iteration `k`) to θ_{k+1}.
    fn step(&mut self, theta: &mut [f64], signal: S, k: usize) -> Result<Stepped, MethodError>;
}

impl<S, F> Step<S> for F
where
    F: FnMut(&mut [f64], S, usize) -> Result<Stepped, MethodError>,
{
    fn step(&mut self, theta: &mut [f64], signal: S, k: usize) -> Result<Stepped, MethodError> {
        self(theta, signal, k)
    }
}

/// What the loop is asked to do.
pub struct Plan {
    /// Most updates; θ is evaluated once more after the last.
    pub iterations: usize,
    /// Names of the first `names.len()` entries of θ (the learned values, stored as the run's
    /// initial and final parameters and logged as `theta/<name>`); entries after them are
    /// auxiliary variables stepped with θ (inverse KKT's costates).
    pub names: Vec<String>,
    /// True values of the named entries, when known: `theta_error` = ‖θ − θ*‖ / ‖θ*‖ is logged
    /// at every iteration and as `final/theta_error`.
    pub truth: Option<Vec<f64>>,
    /// Which named entries are physical sizes that must be positive: a run that ends with one
    /// ≤ 0 fails with an error naming it (missing entries: unconstrained).
    pub positive: Vec<bool>,
}

impl Plan {
    /// `iterations` updates of the values `names`, truth unknown.
    pub fn new(iterations: usize, names: Vec<String>) -> Self {
        Self {
            iterations,
            names,
            truth: None,
            positive: Vec::new(),
        }
    }
    /// Values named `p0`, `p1`, … (network weights, plans).
    pub fn numbered(iterations: usize, count: usize) -> Self {
        Self::new(iterations, (0..count).map(|i| format!("p{i}")).collect())
    }
    /// The plan of a learner of `task`'s learned parameters: their names and true values.
    pub fn learned(task: &Task, iterations: usize) -> Self {
        let mut plan = Self::new(iterations, task.learned_names()).truth(task.learned_truth());
        plan.positive = task
            .learn
            .iter()
            .map(|&i| task.env.params[i].positive)
            .collect();
        plan
    }
    /// With the true values of the named entries.
    pub fn truth(mut self, truth: Vec<f64>) -> Self {
        self.truth = Some(truth);
        self
    }
}

/// Why the loop ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop {
    /// After `Plan::iterations` updates.
    IterationLimit(usize),
    /// The step reached its answer after this many updates.
    Done {
        /// Updates made.
        updates: usize,
        /// What the step said.
        reason: String,
    },
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::IterationLimit(n) => write!(f, "iteration limit ({n} updates)"),
            Stop::Done { updates, reason } => write!(f, "{reason} (after {updates} updates)"),
        }
    }
}

/// The learned values and why the loop ended.
pub struct Outcome {
    /// θ after the last update (every entry, named or auxiliary).
    pub theta: Vec<f64>,
    /// Why the loop ended.
    pub stop: Stop,
}

/// Relative distance `‖θ − θ*‖ / ‖θ*‖`.
pub fn relative_error(truth: &[f64], learned: &[f64]) -> f64 {
    let num: f64 = learned
        .iter()
        .zip(truth)
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    let den: f64 = truth.iter().map(|b| b * b).sum();
    (num / den.max(1e-300)).sqrt()
}

/// Runs the loop from θ_0 = `start`: evaluates θ_k (`evaluate(θ, iteration, ctx)`), logs,
/// and steps, until `plan.iterations` updates are made or the step is done; θ is evaluated
/// once more after the last update. A non-finite metric, a step to a non-finite θ, an
/// evaluation's error or Ctrl-C ends the run with that error; the metrics logged so far stay
/// and the last finite θ is recorded as the run's final parameters.
pub fn learn<S>(
    ctx: &mut RunContext,
    plan: &Plan,
    start: Vec<f64>,
    mut evaluate: impl FnMut(&[f64], Iteration, &mut RunContext) -> Result<Evaluation<S>, MethodError>,
    step: &mut impl Step<S>,
) -> Result<Outcome, MethodError> {
    let mut theta = start;
    let named = |theta: &[f64]| -> Vec<(String, f64)> {
        plan.names
            .iter()
            .cloned()
            .zip(theta.iter().copied())
            .collect()
    };
    ctx.params(ParamKind::Initial, &named(&theta))?;
    let ended = iterate(ctx, plan, &mut theta, &mut evaluate, step);
    ctx.params(ParamKind::Final, &named(&theta))?;
    let stop = ended?;
    // Iterates may pass through non-physical values (the reference code's runs do, and come
    // back); a run may not end on one.
    let non_physical = |i: &usize| plan.positive.get(*i) == Some(&true) && theta[*i] <= 0.0;
    if let Some(i) = (0..theta.len()).find(non_physical) {
        return Err(MethodError::Failed {
            iteration: None,
            reason: format!(
                "it ended with `{}` = {:.4e}, but that is a physical size and must be positive{}",
                plan.names[i],
                theta[i],
                step.hint()
            ),
        });
    }
    if let Some(truth) = &plan.truth {
        ctx.metric("final/theta_error", 0, relative_error(truth, &theta))?;
    }
    ctx.stopped(&stop.to_string())?;
    Ok(Outcome { theta, stop })
}

fn iterate<S>(
    ctx: &mut RunContext,
    plan: &Plan,
    theta: &mut Vec<f64>,
    evaluate: &mut impl FnMut(&[f64], Iteration, &mut RunContext) -> Result<Evaluation<S>, MethodError>,
    step: &mut impl Step<S>,
) -> Result<Stop, MethodError> {
    let finite = |k: usize, metrics: &[(&str, f64)], hint: &str| match metrics
        .iter()
        .find(|(_, v)| !v.is_finite())
    {
        Some((name, v)) => Err(MethodError::at(
            k,
            format!("`{name}` is not finite ({v}){hint}"),
        )),
        None => Ok(()),
    };
    let mut done: Option<String> = None;
    let mut shown = f64::NAN;
    let mut k = 0;
    loop {
        ctx.check_cancel()?;
        let started = Instant::now();
        let it = Iteration {
            index: k,
            last: k >= plan.iterations || done.is_some(),
        };
        let e = evaluate(theta, it, ctx)?;
        let mut metrics = Vec::with_capacity(e.metrics.len() + 3);
        metrics.extend(e.loss.map(|l| ("loss", l)));
        metrics.extend(step.inspect(&e.signal));
        if let Some(truth) = &plan.truth {
            metrics.push(("theta_error", relative_error(truth, theta)));
        }
        metrics.extend(e.metrics);
        finite(k, &metrics, step.hint())?;
        ctx.metrics(it.step(), &metrics)?;
        let named = plan.names.len().min(theta.len());
        if named <= THETA_LOGGED_EVERY_ITERATION
            || (named <= THETA_LOGGED_AT_ITERATES && it.logs_iterate(ctx))
        {
            for (name, v) in plan.names.iter().zip(&theta[..named]) {
                ctx.metric(&format!("theta/{name}"), it.step(), *v)?;
            }
        }
        shown = e.loss.unwrap_or(shown);
        if !it.last {
            let mut next = theta.clone();
            let stepped = step.step(&mut next, e.signal, k)?;
            finite(k, &stepped.metrics, step.hint())?;
            if let Some(i) = next.iter().position(|v| !v.is_finite()) {
                return Err(MethodError::at(
                    k,
                    format!(
                        "the step made θ[{i}]{} non-finite{}",
                        plan.names
                            .get(i)
                            .map_or(String::new(), |n| format!(" (`{n}`)")),
                        step.hint()
                    ),
                ));
            }
            *theta = next;
            ctx.metrics(it.step(), &stepped.metrics)?;
            done = done.or(stepped.done);
        }
        ctx.metric(
            "time/iteration_ms",
            it.step(),
            started.elapsed().as_secs_f64() * 1e3,
        )?;
        ctx.progress(it.step(), plan.iterations as u64, shown);
        if it.last {
            return Ok(match done {
                Some(reason) => Stop::Done { updates: k, reason },
                None => Stop::IterationLimit(k),
            });
        }
        k += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::{Optimizer, OptimizerKind};
    use crate::store::{NewRun, Store};
    use std::sync::atomic::AtomicBool;

    /// A store holding one started run `run`, in a temporary folder.
    fn store() -> (tempfile::TempDir, Store) {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("oclab.db")).unwrap();
        store.upsert_experiment("exp", "", "exp.toml", "").unwrap();
        store
            .begin_run(&NewRun {
                key: "run".into(),
                experiment: "exp".into(),
                env: "env".into(),
                method: "method".into(),
                seed: 0,
                settings_json: "{}".into(),
                code_version: "test".into(),
                host: "host".into(),
                pid: std::process::id(),
            })
            .unwrap();
        (dir, store)
    }

    /// What a run left in the store.
    struct Logged<T> {
        /// What the closure returned.
        out: T,
        /// The metric asked for, by step.
        metric: Vec<(u64, f64)>,
        /// The final parameters.
        finals: Vec<f64>,
        /// The recorded stop reason.
        stop: Option<String>,
    }

    /// Runs `f` with a context of run `run` and returns what it returned and left in the store.
    fn with_context<T>(name: &str, f: impl FnOnce(&mut RunContext) -> T) -> Logged<T> {
        let (dir, store) = store();
        let cancel = AtomicBool::new(false);
        let mut ctx = RunContext::new(
            "run",
            &store,
            0,
            dir.path().to_path_buf(),
            0.1,
            None,
            &cancel,
            indicatif::ProgressBar::hidden(),
            1,
        );
        let out = f(&mut ctx);
        ctx.flush().unwrap();
        let metric = store.metrics("run", Some(name)).unwrap();
        let finals = store
            .params("run")
            .unwrap()
            .into_iter()
            .filter(|(kind, _, _)| *kind == ParamKind::Final)
            .map(|(_, _, v)| v)
            .collect();
        let stop = store.find_run("run").unwrap().stop_reason;
        Logged {
            out,
            metric: metric.iter().map(|r| (r.step, r.value)).collect(),
            finals,
            stop,
        }
    }

    /// ½‖θ − c‖² and its gradient.
    fn quadratic(theta: &[f64]) -> Evaluation<Vec<f64>> {
        let c = [1.0, -2.0];
        let g: Vec<f64> = theta.iter().zip(c).map(|(t, c)| t - c).collect();
        Evaluation::ranked(0.5 * g.iter().map(|v| v * v).sum::<f64>(), g)
    }

    #[test]
    fn a_gradient_learner_runs_to_the_iteration_limit_with_the_shared_logs() {
        let plan = Plan::new(3, vec!["a".into(), "b".into()]).truth(vec![1.0, -2.0]);
        let mut gd = Optimizer::with(OptimizerKind::Gd, 0.5, 2);
        let Logged {
            out,
            metric: loss,
            finals,
            stop,
        } = with_context("loss", |ctx| {
            learn(
                ctx,
                &plan,
                vec![0.0, 0.0],
                |th, _, _| Ok(quadratic(th)),
                &mut gd,
            )
        });
        let out = out.unwrap();
        assert_eq!(out.stop, Stop::IterationLimit(3));
        // Each step halves the distance to c: loss 2.5 · 4^-k at θ_0 … θ_3.
        let want: Vec<(u64, f64)> = (0..4).map(|k| (k, 2.5 * 0.25f64.powi(k as i32))).collect();
        assert_eq!(loss, want);
        assert_eq!(finals, vec![0.875, -1.75]);
        assert_eq!(out.theta, finals);
        assert_eq!(stop.as_deref(), Some("iteration limit (3 updates)"));
    }

    #[test]
    fn a_closed_form_step_is_evaluated_once_more_and_ends_with_its_reason() {
        let plan = Plan::numbered(100, 2);
        let mut solve = |theta: &mut [f64], g: Vec<f64>, _k: usize| {
            // Newton on a quadratic: the minimizer in one step.
            theta.iter_mut().zip(&g).for_each(|(t, g)| *t -= g);
            Ok(Stepped {
                metrics: vec![("step_norm", super::super::optimizer::norm(&g))],
                done: Some("solved in closed form".into()),
            })
        };
        let Logged {
            out,
            metric: loss,
            finals,
            stop,
        } = with_context("loss", |ctx| {
            learn(
                ctx,
                &plan,
                vec![3.0, 3.0],
                |th, _, _| Ok(quadratic(th)),
                &mut solve,
            )
        });
        let out = out.unwrap();
        assert_eq!(loss, vec![(0, 14.5), (1, 0.0)]);
        assert_eq!(finals, vec![1.0, -2.0]);
        assert_eq!(
            out.stop,
            Stop::Done {
                updates: 1,
                reason: "solved in closed form".into()
            }
        );
        assert_eq!(
            stop.as_deref(),
            Some("solved in closed form (after 1 updates)")
        );
    }

    #[test]
    fn a_set_valued_step_shrinks_its_set_until_done() {
        // Bisection for the root of θ − 0.3 on [0, 1]: the signal is the sign of the residual
        // (a one-dimensional cut), the step keeps the interval and moves θ to its centre.
        let plan = Plan::new(1000, vec!["theta".into()]);
        let mut interval = (0.0, 1.0);
        let mut cut = |theta: &mut [f64], above: bool, _k: usize| {
            if above {
                interval.1 = theta[0];
            } else {
                interval.0 = theta[0];
            }
            theta[0] = 0.5 * (interval.0 + interval.1);
            let width = interval.1 - interval.0;
            Ok(Stepped {
                metrics: vec![("width", width)],
                done: (width < 1e-6).then(|| "interval below 1e-6".to_string()),
            })
        };
        let evaluate = |th: &[f64], _: Iteration, _: &mut RunContext| {
            Ok(Evaluation::ranked((th[0] - 0.3).abs(), th[0] > 0.3))
        };
        let Logged {
            out, metric: width, ..
        } = with_context("width", |ctx| {
            learn(ctx, &plan, vec![0.5], evaluate, &mut cut)
        });
        let out = out.unwrap();
        // 1 / 2^20 < 1e-6 ≤ 1 / 2^19: done after the 20th cut, evaluated once more.
        assert_eq!(width.len(), 20);
        assert!(
            matches!(out.stop, Stop::Done { updates: 20, .. }),
            "{:?}",
            out.stop
        );
        assert!((out.theta[0] - 0.3).abs() < 1e-6, "{:?}", out.theta);
    }

    #[test]
    fn a_non_finite_loss_fails_at_its_iteration_and_keeps_the_history() {
        let plan = Plan::new(10, vec!["a".into(), "b".into()]);
        let mut gd = Optimizer::with(OptimizerKind::Gd, 0.5, 2);
        let evaluate = |th: &[f64], it: Iteration, _: &mut RunContext| {
            let mut e = quadratic(th);
            if it.index == 2 {
                e.loss = Some(f64::NAN);
            }
            Ok(e)
        };
        let Logged {
            out,
            metric: loss,
            finals,
            stop,
        } = with_context("loss", |ctx| {
            learn(ctx, &plan, vec![0.0, 0.0], evaluate, &mut gd)
        });
        let err = out.err().expect("a NaN loss fails the run").to_string();
        assert!(
            err.contains("iteration 2")
                && err.contains("`loss` is not finite")
                && err.contains("lr"),
            "{err}"
        );
        assert_eq!(loss.len(), 2, "the two finite evaluations stay logged");
        // θ_2, where it failed, is the run's final parameter vector.
        assert_eq!(finals, vec![0.75, -1.5]);
        assert_eq!(stop, None);
    }

    #[test]
    fn a_step_to_a_non_finite_theta_fails_and_keeps_the_last_finite_one() {
        let plan = Plan::new(10, vec!["a".into(), "b".into()]);
        let mut overflow = |theta: &mut [f64], _: Vec<f64>, _k: usize| {
            theta[1] = f64::INFINITY;
            Ok(Stepped::default())
        };
        let Logged { out, finals, .. } = with_context("loss", |ctx| {
            learn(
                ctx,
                &plan,
                vec![0.0, 0.0],
                |th, _, _| Ok(quadratic(th)),
                &mut overflow,
            )
        });
        let err = out.err().expect("fails").to_string();
        assert!(err.contains("θ[1] (`b`) non-finite"), "{err}");
        assert_eq!(finals, vec![0.0, 0.0]);
    }
}
