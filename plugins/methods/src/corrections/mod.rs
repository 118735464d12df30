//! Learning from directional corrections (thesis chapter 5, spec `ch45-sparse-corrections.md`
//! part 3): the robot plans with its guess θ_k, a person nudges it ("more this way") at a few
//! steps, each round of corrections cuts the set of possible weights through θ_k
//! ([`cut`]), and the next guess is a centre of what remains ([`centre`], [`polytope`]) —
//! by default the centre of the maximum-volume inscribed ellipsoid, whose volume then shrinks by
//! at least `1 − 1/r` per cut (Algorithm 8). The corrections come from a [`player`].

pub mod centre;
pub mod cut;
pub mod player;
pub mod polytope;

pub use centre::{CentreError, CentreRule};
pub use cut::{Correction, Cut, ReducedGradient};
pub use player::{parse_script, KeyMap, Round};
pub use polytope::{iteration_bound, Ellipsoid, Polytope};

use crate::learning::{learn, Evaluation, Iteration, Plan, Stepped};
use nalgebra::DVector;
use oclab_core::store::ParamKind;
use oclab_core::trajlog::Channel;
use oclab_core::{Method, MethodError, RunContext, SettingSpec, SettingValue, Settings, Task};
use oclab_oc::{solve, DdpOptions, Solution};
use rand_chacha::ChaCha8Rng;
use std::cell::RefCell;

/// The `corrections` method plugin.
pub struct Corrections;

/// Who corrects, as the run sees it.
enum Player {
    /// The simulated human with the task's θ* (spec §3.8).
    Simulated {
        truth: DVector<f64>,
        earliest: usize,
        latest: usize,
        per_round: usize,
        rng: ChaCha8Rng,
    },
    /// A recorded game, round by round.
    Script(std::vec::IntoIter<Round>),
}

/// What a round tells the cutting-plane step.
enum Feedback {
    /// A cut through θ_k.
    Cut(Cut),
    /// No correction this round: Ω and θ stay.
    Idle,
    /// The game is over (the player accepted, or the script ran out).
    Ended(String),
}

impl Method for Corrections {
    fn name(&self) -> &'static str {
        "corrections"
    }
    fn summary(&self) -> &'static str {
        "learning cost weights from directional corrections (thesis ch. 5, Algorithm 8): cutting planes through the guess, next guess the centre of the maximum-volume inscribed ellipsoid"
    }
    fn help(&self) -> &'static str {
        "The learned parameters (`learn = [...]`) are the weights θ of a cost linear in them (`cost = \"features\"`, \
         e.g. `features = \"poly\"`); the final cost and every other parameter are known. From the box Ω₀ = \
         [`lower`, `upper`], each round k plans with θ_k by DDP (the lower-cost of a cold and a warm start, the \
         problem being non-convex), takes corrections (a, t) from the player, turns them into the cut \
         hᵀθ + b ≤ 0 with h = Σ G_tᵀa, b = Σ aᵀg_t from the reduced gradient ∇_u J = Gθ + g along the plan \
         (Lemma 5.3.1, one backward sweep), checks Lemma 5.3.2 (|hᵀθ_k + b| ≤ `cut_tolerance`·(‖h‖‖θ_k‖ + |b|), \
         else the plan was not optimal enough for the cut to be valid and the run stops saying so), cuts the \
         polytope and moves to its `centre`: `mve` (maximum-volume inscribed ellipsoid, a barrier method solved \
         in the previous ellipsoid's coordinates), `chebyshev` (largest ball, an LP by clarabel), `analytic` or \
         `gravity` (hit-and-run sampling, `samples`). `player = \"simulated\"`: the human of §5.5 who knows θ* \
         (the env's values of the learned parameters, settable with `--set`), a = −sign(∇_{u_t}J(θ*)) at \
         `per_round` steps t drawn uniformly from `earliest` … `latest`; `player = \"script\"`: the rounds of \
         `script`, one line each (`left@11`, `up+left@10`, `0,-1@34`, `none`, `done`; keys of the map `keys`, \
         Tables 5.1/5.3). `iterations` = 0 runs the bound K = ⌈r ln(R/ε)/−ln(1 − 1/r)⌉ of eq. 5.39 (R the \
         box's largest |bound|, ε = `epsilon`), or a script's rounds. Logs per round k (step k = cuts so far + \
         idle rounds): `theta/<w>`, `theta_error` = ‖θ_k − θ*‖ and `theta_error_sq` (simulated player), \
         `log_det_B` (log det of the MVE of Ω_k, the volume proxy) beside `log_volume_bound` (log det B can \
         be at most k ln(1 − 1/r) + ln Vol(Ω₀) − ln Vol(unit ball) with the MVE rule), `cost`, `pmp_residual`, \
         `cut/h/<w>`, `cut/b`, `cut/residual`, `corrections` and `correction<i>/t`, `correction<i>/a<j>`; `K` \
         at step 0; every plan as an iterate and the last as the final trajectory. An empty polytope \
         (contradictory corrections) ends the run with the history kept."
    }
    fn settings(&self) -> Vec<SettingSpec> {
        let list = |name, help| SettingSpec {
            name,
            kind: oclab_core::SettingKind::FloatList,
            default: SettingValue::FloatList(vec![]),
            help,
        };
        vec![
            list("lower", "lower bounds of the box Ω₀, one per learned weight"),
            list("upper", "upper bounds of the box Ω₀, one per learned weight"),
            SettingSpec::choice("centre", &CentreRule::NAMES, "the next guess: `mve` (maximum-volume inscribed ellipsoid, the thesis's), `chebyshev` (largest inscribed ball), `analytic`, `gravity` (centre of gravity by sampling)"),
            SettingSpec::int("samples", 4000, "hit-and-run samples of the `gravity` centre"),
            SettingSpec::int("iterations", 0, "rounds of corrections; 0: the bound K of eq. 5.39 (simulated player) or the script's rounds"),
            SettingSpec::float("epsilon", 0.1, "accuracy ε of the bound K (eq. 5.39)"),
            SettingSpec::choice("player", &["simulated", "script"], "who corrects: the simulated human who knows θ* (spec §3.8), or the rounds of `script`"),
            SettingSpec::text("script", "", "a recorded game, one line per round: strokes KEY@t (keys of `keys`, `+` for keys pressed together) or a1,a2,…@t, `none`, `done`; `#` comments"),
            SettingSpec::choice("keys", &KeyMap::NAMES, "the key map of `script`: `arm` (Table 5.1: up/down joint 1, left/right joint 2) or `quadrotor` (Table 5.3: up, down, w, s, a, d)"),
            SettingSpec::int("earliest", 0, "simulated player: first control step a correction may come at"),
            SettingSpec::int("latest", -1, "simulated player: last control step a correction may come at (−1: the horizon's last)"),
            SettingSpec::int("per_round", 1, "simulated player: corrections per round"),
            SettingSpec::float("cut_tolerance", 1e-4, "Lemma 5.3.2 check: largest |hᵀθ_k + b|/(‖h‖‖θ_k‖ + |b|) of a valid cut"),
            SettingSpec::choice("starts", &["cold_and_warm", "warm", "cold"], "plan each round from zero controls (or the env's guess), from the previous plan, or both keeping the lower cost"),
            SettingSpec::int("max_iterations", 500, "DDP iteration cap of each plan"),
            SettingSpec::float("tolerance", 1e-9, "DDP stopping tolerance (scaled PMP residual) of each plan"),
        ]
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
        let setup = Setup::new(task, settings, ctx)?;
        setup.run(task, settings, ctx)
    }
}

/// A run's checked settings.
struct Setup {
    box0: Polytope,
    rule: CentreRule,
    samples: usize,
    iterations: usize,
    bound: Option<usize>,
    /// `ln Vol(Ω₀) − ln Vol(unit ball)`: where `log_volume_bound` starts.
    log_volume0: f64,
    player: RefCell<Player>,
    truth: Option<DVector<f64>>,
    cut_tolerance: f64,
    opts: DdpOptions,
    starts: String,
    /// The generator of the `gravity` centre's samples.
    sampler: RefCell<ChaCha8Rng>,
}

/// The search set after the cuts so far and its maximum-volume ellipsoid.
struct Search {
    poly: Polytope,
    ellipsoid: Ellipsoid,
    cuts: usize,
}

fn failed(reason: impl std::fmt::Display) -> MethodError {
    MethodError::Failed {
        iteration: None,
        reason: reason.to_string(),
    }
}

impl Setup {
    fn new(task: &Task, settings: &Settings, ctx: &RunContext) -> Result<Self, MethodError> {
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
        let rule = CentreRule::parse(settings.text("centre")).expect("a choice");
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
                    rng: ctx.rng(11),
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
        let widths: f64 = lower.iter().zip(upper).map(|(l, u)| (u - l).ln()).sum();
        let half = 0.5 * r as f64;
        let log_unit_ball = half * std::f64::consts::PI.ln() - ln_gamma_half_integer(half + 1.0);
        Ok(Self {
            box0,
            rule,
            samples: settings.count("samples").max(1),
            iterations,
            bound,
            log_volume0: widths - log_unit_ball,
            player: RefCell::new(player),
            truth,
            cut_tolerance: settings.float("cut_tolerance"),
            opts: DdpOptions {
                max_iterations: settings.count("max_iterations"),
                tolerance: settings.float("tolerance"),
                ..DdpOptions::default()
            },
            starts: settings.text("starts").to_string(),
            sampler: RefCell::new(ctx.rng(12)),
        })
    }

    fn run(
        self,
        task: &Task,
        _settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError> {
        let names = task.learned_names();
        let r = names.len();
        if let Some(k) = self.bound {
            ctx.metric("K", 0, k as f64)?;
        }
        if let Some(truth) = &self.truth {
            let named: Vec<(String, f64)> =
                names.iter().cloned().zip(truth.iter().copied()).collect();
            ctx.params(ParamKind::True, &named)?;
        }
        let first = centre::mve(&self.box0, None).map_err(failed)?;
        let start = match self.rule {
            CentreRule::Mve => first.d.clone(),
            _ => self.centre(&self.box0, &first, 0)?,
        };
        let state = RefCell::new(Search {
            poly: self.box0.clone(),
            ellipsoid: first,
            cuts: 0,
        });
        let mut warm: Option<Solution> = None;
        let model_m = task.model().info().m();
        let evaluate = |theta: &[f64], it: Iteration, ctx: &mut RunContext| {
            let k = it.index;
            let theta = DVector::from_column_slice(theta);
            let sol = self.plan(task, theta.as_slice(), warm.as_ref(), k)?;
            let mut metrics = vec![("cost", sol.cost), ("pmp_residual", sol.pmp_residual)];
            let search = state.borrow();
            metrics.push(("log_det_B", search.ellipsoid.log_det()));
            metrics.push((
                "log_volume_bound",
                self.log_volume0 + search.cuts as f64 * (1.0 - 1.0 / r as f64).ln(),
            ));
            drop(search);
            if let Some(truth) = &self.truth {
                let e = (&theta - truth).norm();
                metrics.push(("theta_error", e));
                metrics.push(("theta_error_sq", e * e));
            }
            if it.logs_iterate(ctx) {
                ctx.trajectory(
                    Channel::Iterate,
                    it.step(),
                    &sol.traj,
                    Some(&sol.costate),
                    Some(sol.cost),
                    None,
                )?;
            }
            if it.last {
                ctx.trajectory(
                    Channel::Final,
                    0,
                    &sol.traj,
                    Some(&sol.costate),
                    Some(sol.cost),
                    None,
                )?;
            }
            let feedback = if it.last {
                Feedback::Idle
            } else {
                let grad = ReducedGradient::along(
                    task.model(),
                    &task.disc,
                    &task.with_learned(theta.as_slice()),
                    &task.learn,
                    &sol.traj,
                );
                self.feedback(&grad, &theta, k, &names, model_m, ctx)?
            };
            warm = Some(sol);
            let mut e = Evaluation::unranked(feedback);
            e.metrics = metrics;
            Ok(e)
        };
        let mut step =
            |theta: &mut [f64], feedback: Feedback, k: usize| -> Result<Stepped, MethodError> {
                match feedback {
                    Feedback::Idle => Ok(Stepped::default()),
                    Feedback::Ended(why) => Ok(Stepped {
                        metrics: vec![],
                        done: Some(why),
                    }),
                    Feedback::Cut(cut) => {
                        let mut search = state.borrow_mut();
                        search.poly.cut(&cut.h, cut.b);
                        let next = centre::mve(&search.poly, Some(&search.ellipsoid))
                            .map_err(|e| MethodError::at(k, e))?;
                        let centre = match self.rule {
                            CentreRule::Mve => next.d.clone(),
                            _ => self.centre(&search.poly, &next, k)?,
                        };
                        search.ellipsoid = next;
                        search.cuts += 1;
                        theta.copy_from_slice(centre.as_slice());
                        Ok(Stepped::default())
                    }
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
}

impl Setup {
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

    /// The player's corrections of the plan whose reduced gradient is `grad`, as a cut through
    /// θ_k (checked by Lemma 5.3.2), logged.
    fn feedback(
        &self,
        grad: &ReducedGradient,
        theta: &DVector<f64>,
        k: usize,
        names: &[String],
        m: usize,
        ctx: &mut RunContext,
    ) -> Result<Feedback, MethodError> {
        let corrections = match &mut *self.player.borrow_mut() {
            Player::Simulated {
                truth,
                earliest,
                latest,
                per_round,
                rng,
            } => player::simulated(grad, truth, *earliest, *latest, *per_round, rng),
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
            debug_assert_eq!(c.a.len(), m);
            ctx.metric(&format!("correction{i}/t"), step, c.t as f64)?;
            for (j, v) in c.a.iter().enumerate() {
                ctx.metric(&format!("correction{i}/a{j}"), step, *v)?;
            }
        }
        let cut = grad.cut(&corrections);
        let residual = cut.relative_residual(theta);
        for (name, v) in names.iter().zip(cut.h.iter()) {
            ctx.metric(&format!("cut/h/{name}"), step, *v)?;
        }
        ctx.metrics(step, &[("cut/b", cut.b), ("cut/residual", residual)])?;
        if cut.h.iter().all(|&v| v == 0.0) {
            return Err(MethodError::at(
                k,
                "the corrections give a zero cut normal h: the learned weights do not change the plan's gradient at those steps (features that vanish along the plan); correct at other steps",
            ));
        }
        if !(residual <= self.cut_tolerance) {
            return Err(MethodError::at(
                k,
                format!(
                    "the cut does not pass through θ_k: |hᵀθ_k + b| / (‖h‖‖θ_k‖ + |b|) = {residual:.2e} > settings.cut_tolerance = {:.1e} (Lemma 5.3.2) — the plan is not optimal enough for the correction to give a valid cut; lower settings.tolerance or raise settings.max_iterations",
                    self.cut_tolerance
                ),
            ));
        }
        Ok(Feedback::Cut(cut))
    }

    /// The centre of `poly` by the run's rule other than the MVE, computed in the coordinates of
    /// its MVE `ellipsoid`.
    fn centre(
        &self,
        poly: &Polytope,
        ellipsoid: &Ellipsoid,
        k: usize,
    ) -> Result<DVector<f64>, MethodError> {
        let found = match self.rule {
            CentreRule::Mve => Ok(ellipsoid.d.clone()),
            CentreRule::Chebyshev => centre::chebyshev(poly, Some(ellipsoid)).map(|(c, _)| c),
            CentreRule::Analytic => centre::analytic(poly, Some(ellipsoid)),
            CentreRule::Gravity => centre::gravity(
                poly,
                Some(ellipsoid),
                self.samples,
                &mut *self.sampler.borrow_mut(),
            ),
        };
        found.map_err(|e| MethodError::at(k, e))
    }
}

/// `ln Γ(x)` for x a positive multiple of ½ (the unit ball's volume π^{r/2}/Γ(r/2 + 1)).
fn ln_gamma_half_integer(x: f64) -> f64 {
    // Γ(1) = 1, Γ(½) = √π, Γ(x + 1) = x Γ(x).
    let (mut v, mut acc) = if (x.fract() - 0.5).abs() < 1e-12 {
        (0.5, 0.5 * std::f64::consts::PI.ln())
    } else {
        (1.0, 0.0)
    };
    while v + 0.5 < x {
        acc += v.ln();
        v += 1.0;
    }
    acc
}
