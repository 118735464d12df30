//! Learning from directional corrections (thesis chapter 5, spec `ch45-sparse-corrections.md`
//! part 3): the robot plans with its guess θ_k, a person nudges it ("more this way") at a few
//! steps, and the robot updates θ. Every learner here runs the same [`Session`]: plan, take the
//! [`player`]'s corrections, hand them to a [`Learner`], repeat.
//!
//! * [`cutting_plane`] — the thesis's method (`corrections`, Algorithm 8): each round cuts the
//!   set of possible weights through θ_k ([`cut`]) and moves to a centre of what remains
//!   ([`centre`], [`polytope`]), by default that of the maximum-volume inscribed ellipsoid;
//! * [`deformation`] — the baseline of §5.5.3 (`corrections.deformation`): the correction
//!   deforms the trajectory, and θ follows the feature difference (eq. 5.51).

pub mod centre;
pub mod cut;
pub mod cutting_plane;
pub mod deformation;
pub mod player;
pub mod polytope;

pub use centre::{CentreError, CentreRule};
pub use cut::{Correction, Cut, ReducedGradient};
pub use cutting_plane::Corrections;
pub use deformation::Deformation;
pub use player::{parse_script, script_rounds, KeyMap, Round};
pub use polytope::{iteration_bound, Ellipsoid, Polytope};

use crate::learning::{learn, Evaluation, Iteration, Plan, Stepped};
use nalgebra::DVector;
use oclab_core::store::ParamKind;
use oclab_core::trajlog::Channel;
use oclab_core::{MethodError, RunContext, SettingSpec, Settings, Task};
use oclab_oc::{solve, DdpOptions, Solution};
use rand_chacha::ChaCha8Rng;
use std::cell::RefCell;

/// The settings every correction learner shares: the box Ω₀, the rounds, the player and the
/// planner.
pub fn common_settings() -> Vec<SettingSpec> {
    vec![
        SettingSpec::list("lower", "lower bounds of the box Ω₀, one per learned weight"),
        SettingSpec::list("upper", "upper bounds of the box Ω₀, one per learned weight"),
        SettingSpec::int("iterations", 0, "rounds of corrections; 0: the bound K of eq. 5.39 (simulated player) or the script's rounds").at_least(0.0),
        SettingSpec::float("epsilon", 0.1, "accuracy ε of the bound K (eq. 5.39)").at_least(0.0),
        SettingSpec::choice("player", &["simulated", "script"], "who corrects: the simulated human who knows θ* (spec §3.8), or the rounds of `script`"),
        SettingSpec::text("script", "", "a recorded game, one line per round: strokes KEY@t (keys of `keys`, `+` for keys pressed together) or a1,a2,…@t, `none`, `done`; `#` comments"),
        SettingSpec::choice("keys", &KeyMap::NAMES, "the key map of `script`: `arm` (Table 5.1: up/down joint 1, left/right joint 2) or `quadrotor` (Table 5.3: up, down, w, s, a, d)"),
        SettingSpec::int("earliest", 0, "simulated player: first control step a correction may come at").at_least(0.0),
        SettingSpec::int("latest", -1, "simulated player: last control step a correction may come at (−1: the horizon's last)").at_least(-1.0),
        SettingSpec::int("per_round", 1, "simulated player: corrections per round").at_least(1.0),
        SettingSpec::choice("starts", &["cold_and_warm", "warm", "cold"], "plan each round from zero controls (or the env's guess), from the previous plan, or both keeping the lower cost"),
        SettingSpec::int("max_iterations", 500, "DDP iteration cap of each plan").at_least(0.0),
        SettingSpec::float("tolerance", 1e-9, "DDP stopping tolerance (scaled PMP residual) of each plan").at_least(0.0),
    ]
}

/// What the session hands a learner each round.
pub struct RoundData<'a> {
    /// The round (0-based; the metrics' step).
    pub k: usize,
    /// θ_k.
    pub theta: &'a DVector<f64>,
    /// The plan at θ_k.
    pub plan: &'a Solution,
    /// Its reduced gradient `∇_u J = Gθ + g`.
    pub grad: &'a ReducedGradient,
    /// The player's corrections (at least one).
    pub corrections: &'a [Correction],
}

/// How a learner turns rounds of corrections into guesses.
pub trait Learner {
    /// What a round of corrections tells the update.
    type Signal;
    /// θ_0 (in the box Ω₀).
    fn start(&mut self, box0: &Polytope) -> Result<DVector<f64>, MethodError>;
    /// Metrics logged with every evaluation of θ_k (the search set's volume).
    fn metrics(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
    /// Interprets a round (logging what it derives through `ctx`); an error ends the run.
    fn interpret(
        &mut self,
        round: &RoundData,
        names: &[String],
        ctx: &mut RunContext,
    ) -> Result<Self::Signal, MethodError>;
    /// θ_k → θ_{k+1}.
    fn update(
        &mut self,
        theta: &mut [f64],
        signal: Self::Signal,
        k: usize,
    ) -> Result<(), MethodError>;
}

/// Who corrects, as the session sees it.
enum Player {
    /// The simulated human with the task's θ* (spec §3.8).
    Simulated {
        truth: DVector<f64>,
        earliest: usize,
        latest: usize,
        per_round: usize,
        rng: Box<ChaCha8Rng>,
    },
    /// A recorded game, round by round.
    Script(std::vec::IntoIter<Round>),
}

/// What a round tells the update.
enum Feedback<S> {
    /// The learner's reading of the corrections.
    Corrected(S),
    /// No correction this round: θ stays.
    Idle,
    /// The game is over (the player accepted, or the script ran out).
    Ended(String),
}

/// A run's checked common settings and its player.
pub struct Session {
    /// The box Ω₀.
    pub box0: Polytope,
    /// Most rounds.
    pub iterations: usize,
    /// The bound K of eq. 5.39, when ε and R allow it.
    pub bound: Option<usize>,
    /// θ*, when the player knows it.
    pub truth: Option<DVector<f64>>,
    player: RefCell<Player>,
    opts: DdpOptions,
    starts: String,
}

/// A failure before any round.
fn failed(reason: impl std::fmt::Display) -> MethodError {
    MethodError::Failed {
        iteration: None,
        reason: reason.to_string(),
    }
}

impl Session {
    /// Checks the common settings against `task` (the error names the setting).
    pub fn new(task: &Task, settings: &Settings, ctx: &RunContext) -> Result<Self, MethodError> {
        let r = task.learn.len();
        let (lower, upper) = (settings.floats("lower"), settings.floats("upper"));
        if lower.len() != r || upper.len() != r {
            return Err(failed(format!(
                "settings.lower and settings.upper must give the box Ω₀ with one bound per learned weight ({r}: {}); they have {} and {}",
                task.learned_names().join(", "),
                lower.len(),
                upper.len()
            )));
        }
        let box0 = Polytope::boxed(lower, upper)
            .map_err(|e| failed(format!("settings.lower/upper: {e}")))?;
        let epsilon = settings.float("epsilon");
        let radius = lower
            .iter()
            .chain(upper)
            .fold(0.0_f64, |acc, v| acc.max(v.abs()));
        let bound = iteration_bound(r, radius, epsilon);
        let horizon = task.horizon;
        let m = task.model().info().m();
        let (player, truth, rounds) = match settings.text("player") {
            "script" => {
                let keys = KeyMap::parse(settings.text("keys")).expect("a choice");
                let rounds = parse_script(settings.text("script"), keys, m, horizon)
                    .map_err(|e| failed(format!("settings.script: {e}")))?;
                let count = rounds.len();
                (Player::Script(rounds.into_iter()), None, Some(count))
            }
            _ => {
                let truth = DVector::from_vec(task.learned_truth());
                if box0.violation(&truth) >= 0.0 {
                    return Err(failed(format!(
                        "θ* = {:?} (the env's values of {}) is not inside the box Ω₀ = [{lower:?}, {upper:?}]: the simulated human's corrections would empty it",
                        truth.as_slice(),
                        task.learned_names().join(", ")
                    )));
                }
                let earliest = settings.count("earliest");
                let latest = match settings.int("latest") {
                    -1 => horizon - 1,
                    l => usize::try_from(l).unwrap_or(usize::MAX),
                };
                if earliest > latest || latest >= horizon {
                    return Err(failed(format!(
                        "settings.earliest = {earliest}, latest = {}: corrections come at control steps 0 … {} (earliest ≤ latest)",
                        settings.int("latest"),
                        horizon - 1
                    )));
                }
                let player = Player::Simulated {
                    truth: truth.clone(),
                    earliest,
                    latest,
                    per_round: settings.count("per_round").max(1),
                    rng: Box::new(ctx.rng(11)),
                };
                (player, Some(truth), None)
            }
        };
        let iterations = match (settings.count("iterations"), rounds, bound) {
            (0, Some(rounds), _) => rounds,
            (0, None, Some(k)) => k,
            (0, None, None) => {
                return Err(failed(format!(
                    "settings.iterations = 0 asks for the bound K, which needs 0 < epsilon < R (epsilon = {epsilon}, R = {radius}); set iterations"
                )))
            }
            (k, _, _) => k,
        };
        Ok(Self {
            box0,
            iterations,
            bound,
            truth,
            player: RefCell::new(player),
            opts: DdpOptions {
                max_iterations: settings.count("max_iterations"),
                tolerance: settings.float("tolerance"),
                ..DdpOptions::default()
            },
            starts: settings.text("starts").to_string(),
        })
    }

    /// Plays the rounds with `learner` on the shared learning loop. Logs per round k
    /// `theta/<w>`, `theta_error` = ‖θ_k − θ*‖ and `theta_error_sq` (when θ* is known), `cost`,
    /// `pmp_residual`, `corrections`, `correction<i>/t`, `correction<i>/a<j>` and the learner's
    /// metrics; `K` at step 0; every plan as an iterate, the last as the final trajectory.
    pub fn run(
        &self,
        task: &Task,
        ctx: &mut RunContext,
        learner: impl Learner,
    ) -> Result<(), MethodError> {
        let names = task.learned_names();
        if let Some(k) = self.bound {
            ctx.metric("K", 0, k as f64)?;
        }
        if let Some(truth) = &self.truth {
            let named: Vec<(String, f64)> =
                names.iter().cloned().zip(truth.iter().copied()).collect();
            ctx.params(ParamKind::True, &named)?;
        }
        let learner = RefCell::new(learner);
        let start = learner.borrow_mut().start(&self.box0)?;
        let mut warm: Option<Solution> = None;
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let theta = DVector::from_column_slice(theta);
            let sol = self.plan(task, theta.as_slice(), warm.as_ref(), it.index)?;
            let mut metrics = vec![("cost", sol.cost), ("pmp_residual", sol.pmp_residual)];
            metrics.extend(learner.borrow().metrics());
            if let Some(truth) = &self.truth {
                let e = (&theta - truth).norm();
                metrics.push(("theta_error", e));
                metrics.push(("theta_error_sq", e * e));
            }
            let log = |channel, index, ctx: &mut RunContext| {
                ctx.trajectory(
                    channel,
                    index,
                    &sol.traj,
                    Some(&sol.costate),
                    Some(sol.cost),
                    None,
                )
            };
            if it.logs_iterate(ctx) {
                log(Channel::Iterate, it.step(), ctx)?;
            }
            if it.last {
                log(Channel::Final, 0, ctx)?;
            }
            let feedback = if it.last {
                Feedback::Idle
            } else {
                self.round(task, &theta, &sol, it.index, &names, &learner, ctx)?
            };
            warm = Some(sol);
            let mut e = Evaluation::unranked(feedback);
            e.metrics = metrics;
            Ok(e)
        };
        let mut step = |theta: &mut [f64], feedback: Feedback<_>, k: usize| match feedback {
            Feedback::Idle => Ok(Stepped::default()),
            Feedback::Ended(why) => Ok(Stepped {
                metrics: vec![],
                done: Some(why),
            }),
            Feedback::Corrected(signal) => {
                learner.borrow_mut().update(theta, signal, k)?;
                Ok(Stepped::default())
            }
        };
        let plan = Plan::new(self.iterations, names.clone());
        let outcome = learn(ctx, &plan, start.as_slice().to_vec(), evaluate, &mut step)?;
        if let Some(truth) = &self.truth {
            let e = (DVector::from_vec(outcome.theta) - truth).norm();
            ctx.metric("final/theta_error", 0, e)?;
        }
        Ok(())
    }

    /// One round at θ_k: the player's corrections of `plan`, logged, read by the learner.
    #[allow(clippy::too_many_arguments)]
    fn round<L: Learner>(
        &self,
        task: &Task,
        theta: &DVector<f64>,
        plan: &Solution,
        k: usize,
        names: &[String],
        learner: &RefCell<L>,
        ctx: &mut RunContext,
    ) -> Result<Feedback<L::Signal>, MethodError> {
        let params = task.with_learned(theta.as_slice());
        let grad =
            ReducedGradient::along(task.model(), &task.disc, &params, &task.learn, &plan.traj);
        let corrections = match &mut *self.player.borrow_mut() {
            Player::Simulated {
                truth,
                earliest,
                latest,
                per_round,
                rng,
            } => player::simulated(&grad, truth, *earliest, *latest, *per_round, &mut **rng),
            Player::Script(rounds) => match rounds.next() {
                Some(Round::Correct(c)) => c,
                Some(Round::Done) => {
                    return Ok(Feedback::Ended(
                        "the player accepted the motion (`done`)".into(),
                    ))
                }
                None => return Ok(Feedback::Ended("the script's rounds are played".into())),
            },
        };
        let step = k as u64;
        ctx.metric("corrections", step, corrections.len() as f64)?;
        if corrections.is_empty() {
            return Ok(Feedback::Idle);
        }
        for (i, c) in corrections.iter().enumerate() {
            ctx.metric(&format!("correction{i}/t"), step, c.t as f64)?;
            for (j, v) in c.a.iter().enumerate() {
                ctx.metric(&format!("correction{i}/a{j}"), step, *v)?;
            }
        }
        let data = RoundData {
            k,
            theta,
            plan,
            grad: &grad,
            corrections: &corrections,
        };
        let signal = learner.borrow_mut().interpret(&data, names, ctx)?;
        Ok(Feedback::Corrected(signal))
    }
}

impl Session {
    /// The plan at θ (the learned weights) at round `k`: DDP from a cold start, from the previous
    /// plan, or both keeping the lower cost (the problem is non-convex: spec §3.8.4 saw an
    /// unconverged plan give a wrong cut).
    fn plan(
        &self,
        task: &Task,
        theta: &[f64],
        warm: Option<&Solution>,
        k: usize,
    ) -> Result<Solution, MethodError> {
        let params = task.with_learned(theta);
        let problem = task.problem(&task.x0[0], &params)?;
        let cold = task.env.cold_start(&params, task.horizon);
        let warm = warm.map(|s| s.traj.u.clone());
        let mut starts: Vec<(&str, Option<&[DVector<f64>]>)> = Vec::new();
        if self.starts != "warm" || warm.is_none() {
            starts.push(("cold", cold.as_deref()));
        }
        if self.starts != "cold" {
            if let Some(w) = warm.as_deref() {
                starts.push(("warm", Some(w)));
            }
        }
        let mut best: Option<Solution> = None;
        let mut errors = Vec::new();
        for (name, guess) in starts {
            match solve(&problem, guess, &self.opts) {
                Ok(sol) if best.as_ref().is_none_or(|b| sol.cost < b.cost) => best = Some(sol),
                Ok(_) => {}
                Err(e) => errors.push(format!("{name} start: {e}")),
            }
        }
        best.ok_or_else(|| {
            MethodError::at(
                k,
                format!(
                    "planning at θ = {theta:?} failed ({}); raise settings.max_iterations or loosen settings.tolerance",
                    errors.join("; ")
                ),
            )
        })
    }
}
